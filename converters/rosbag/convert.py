"""ROS bag -> unified Recordings: topic discovery, decoding, frames, resampling, lanes, tables."""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from samllm.converters.build import Agents, States, build_recording, straight_road
from samllm.converters.rosbag import messages as M
from samllm.converters.rosbag.resample import resample, track_derivative
from samllm.converters.rosbag.road import (
    Carriageway,
    Road,
    infer_carriageway_markings,
    read_road,
    road_heading,
)
from samllm.converters.rosbag.source import BagSource, MultiBagSource, Topic, open_bags
from samllm.converters.rosbag.transforms import DEFAULT_FIXED_FRAMES, FrameGraph, qmul, rotate, yaw
from samllm.converters.rosbag.typedefs import DefinitionError, candidates
from samllm.converters.rosbag.walker import Walker, WalkerError
from samllm.errors import SourceError
from samllm.recording import Recording

BATCH_BYTES = 4 << 20  # raw bytes walked at once per topic: bounds memory, keeps numpy calls few
MIN_ROAD_ROTATION = np.deg2rad(1.0)  # an inferred road direction closer than this to map x is taken as x
SLOW = 0.5  # m/s: below it the heading from the velocity is not trusted
DEFAULT_SIZE = {
    "car": (4.5, 1.8),
    "truck": (12.0, 2.5),
    "bus": (12.0, 2.55),
    "van": (5.0, 2.0),
    "motorcycle": (2.2, 0.8),
    "bicycle": (1.8, 0.6),
    "pedestrian": (0.5, 0.5),
    "unknown": (4.5, 1.8),
}


class RosbagWarning(UserWarning):
    """Something in a bag was skipped or repaired; the message names the topic and what was done."""


#: m/s: faster than any road vehicle (540 km/h).
MAX_SPEED = 150.0
#: m: 10,000 km from the fixed frame's origin (x = 1e308 overflowed Arrow's arithmetic).
MAX_POSITION = 1e7


def _warn(text: str) -> None:
    warnings.warn(text, RosbagWarning, stacklevel=3)


@dataclass
class _TopicState:
    """Decoding state of one topic: its walker (chosen on the first message), pending raw messages, parts."""

    topic: Topic
    decoder: Any
    cands: list[tuple[str, dict]]
    cdr: bool
    walker: Walker | None = None
    pending: list[bytes] = field(default_factory=list)
    pending_log: list[int] = field(default_factory=list)
    pending_bytes: int = 0
    parts: list[dict] = field(default_factory=list)
    stamps: list[np.ndarray] = field(default_factory=list)
    bad: int = 0
    failed: str | None = None


def read_bag(
    path: str | Path | Sequence[str | Path],
    topic: str | Sequence[str] | None = None,
    lanes: str | Path | None = None,
    time_source: str = "header",
    rate: float = 25.0,
    max_gap: float = 0.5,
    fixed_frames: Sequence[str] = DEFAULT_FIXED_FRAMES,
    tf_tolerance: float = 0.2,
    recording_id: str | None = None,
    exclude_topics: Sequence[str] = (),
) -> list[Recording]:
    """Convert a ROS 1 or ROS 2 bag (or several, read as one) into unified Recordings, one per object topic.

    Args:
        path: a ROS 1 `.bag`, a ROS 2 bag folder (sqlite3 or mcap storage), a `.db3` or a `.mcap` file; or a
            list of them, read as one bag (split ROS 2 bags, consecutive ROS 1 bags; messages merged in
            log-time order, like rosbags' AnyReader over several paths).
        topic: topic(s) to convert (object lists or odometry), names or glob patterns (`/perception/*`);
            default: every object-list topic, or when there is none, all odometry topics together (one
            vehicle per topic).
        exclude_topics: names or glob patterns of topics never read (objects, ego odometry or /tf).
        lanes: a road description file (YAML/JSON, see `road.py`); default: lanes inferred from the tracks.
        time_source: "header" (the messages' header stamps, default) or "log" (the bag's receive time).
        rate: output frame rate (Hz).
        max_gap: a track with no state for longer than this (s) is split into two agents.
        fixed_frames: frame ids taken as fixed (objects in them are used as they are).
        tf_tolerance: how far (s) a stamp may lie outside the transform samples and still be moved.
        recording_id: id of the (first) recording; default: the bag's name (plus the topic when several).

    Returns:
        Validated Recordings (`meta["source"]` "rosbag1"/"rosbag2"; extra_metadata holds the agent id
        mapping, see the package docstring).

    Raises:
        SourceError: unreadable/truncated bag, unknown or empty topic, no convertible topic, an object
            frame that cannot be moved into a fixed frame. Skipped topics and repairs are RosbagWarnings.
    """
    paths = [Path(path)] if isinstance(path, str | Path) else [Path(p) for p in path]
    if not paths:
        raise SourceError("no bag given")
    path = paths[0]  # names the recording and the messages; source_path lists every bag
    _check_options(path, time_source, rate, max_gap)
    road = read_road(lanes) if lanes is not None else None
    src, (chosen, ego, tf_topics), states = _decode_topics(paths, topic, exclude_topics, time_source == "log")
    graph = _frame_graph(states, tf_topics, ego, fixed_frames, tf_tolerance)
    recs = []
    groups = _groups(chosen, src.topics)
    for gi, names in enumerate(groups):
        usable = [n for n in names if n in states and not states[n].failed and states[n].parts]
        if usable:
            rid = _recording_id(path, names, len(groups), recording_id, first=gi == 0)
            rec = _build(path, src, [states[n] for n in usable], graph, road, rate, max_gap, time_source, rid)
            recs.append(_with_paths(rec, paths))
    if not recs:
        tried = ", ".join(f"{n} ({src.topics[n].msgtype})" for n in chosen)
        raise SourceError(f"no object states could be read from the selected topics: {tried}", path)
    return recs


def _with_paths(rec: Recording, paths: list[Path]) -> Recording:
    """A recording read from several bags lists them all (source_path, rosbag.paths)."""
    if len(paths) > 1:
        rec.meta["source_path"] = ", ".join(str(p) for p in paths)
        rec.extra_metadata["rosbag.paths"] = json.dumps([str(p) for p in paths])
    return rec


def _decode_topics(
    paths: list[Path], topic: str | Sequence[str] | None, exclude: Sequence[str], use_log: bool
) -> tuple[BagSource | MultiBagSource, tuple[list[str], list[str], list[str]], dict[str, _TopicState]]:
    """(the bag source, its (object, ego odometry, tf) topics, their decoded states); skipped topics and
    skipped messages are warned about."""
    with open_bags(paths) as src:
        chosen, ego, tf_topics = _select_topics(src, topic, exclude)
        states = {}
        for name in chosen + ego + tf_topics:
            st = _prepare(src, src.topics[name])
            if st is not None:
                states[name] = st
        _decode_all(src, states, use_log)
    for st in states.values():
        if st.failed:
            _warn(f"{paths[0]}: topic {st.topic.name} ({st.topic.msgtype}) skipped: {st.failed}")
        elif st.bad:
            _warn(
                f"{paths[0]}: topic {st.topic.name}: {st.bad} messages do not match its definition and were "
                "skipped"
            )
    return src, (chosen, ego, tf_topics), states


def _check_options(path: Path, time_source: str, rate: float, max_gap: float) -> None:
    if time_source not in ("header", "log"):
        raise SourceError(f"time_source must be 'header' or 'log', got {time_source!r}", path)
    if not rate > 0:
        raise SourceError(f"rate must be positive, got {rate}", path)
    if not max_gap > 0:
        raise SourceError(f"max_gap must be positive, got {max_gap}", path)


def _frame_graph(
    states: dict[str, _TopicState],
    tf_topics: list[str],
    ego: list[str],
    fixed_frames: Sequence[str],
    tf_tolerance: float,
) -> FrameGraph:
    """The transforms of the /tf topics and the ego odometry topics, as one graph over frame ids."""
    graph = FrameGraph(tuple(fixed_frames), tf_tolerance)
    for name in tf_topics + ego:
        st = states.get(name)
        if st is None or st.failed:
            continue
        for part in st.parts:
            graph.add(
                part["parent"],
                part["child"],
                part["t_ns"],
                part["pos"],
                part["quat"],
                name,
                static=name.rstrip("/").endswith("tf_static"),
                odometry=name in ego,
            )
    graph.finish()
    return graph


def _is_pattern(text: str) -> bool:
    return any(c in text for c in "*?[")


def _select_topics(
    src: BagSource | MultiBagSource, topic: str | Sequence[str] | None, exclude: Sequence[str] = ()
) -> tuple[list[str], list[str], list[str]]:
    """(topics to convert, ego odometry topics, tf topics); `topic` and `exclude` take names or globs."""
    from fnmatch import fnmatchcase

    excluded = {n for n in src.topics if any(fnmatchcase(n, pat) for pat in exclude)}
    by_type: dict[str, list[str]] = {}
    for name, t in sorted(src.topics.items()):
        if name not in excluded:
            by_type.setdefault(t.msgtype, []).append(name)
    objects = [n for ty in M.OBJECT_TYPES for n in by_type.get(ty, [])]
    odoms = by_type.get(M.ODOMETRY, [])
    tfs = by_type.get(M.TF, [])
    if topic is not None:
        given = [topic] if isinstance(topic, str) else list(topic)
        chosen = _given_topics(src, given, excluded, objects + odoms)
    else:
        chosen = _default_topics(src, objects, odoms)
    ego = [n for n in odoms if n not in chosen and src.topics[n].count > 0]
    return chosen, ego, [n for n in tfs if src.topics[n].count > 0]


def _given_topics(
    src: BagSource | MultiBagSource, given: list[str], excluded: set[str], convertible: list[str]
) -> list[str]:
    """The topics named (or matched by glob patterns) in `given`, each checked: convertible, not empty."""
    from fnmatch import fnmatchcase

    listing = ", ".join(f"{n} ({src.topics[n].msgtype})" for n in convertible) or "none"
    wanted = []
    for pat in given:
        if not _is_pattern(pat):
            if pat in excluded:
                raise SourceError(f"topic {pat!r} is both selected and excluded", src.path)
            wanted.append(pat)
            continue
        hits = [n for n in convertible if fnmatchcase(n, pat)]
        if not hits:
            raise SourceError(
                f"no convertible topic matches {pat!r}; convertible topics: {listing}", src.path
            )
        wanted.extend(h for h in hits if h not in wanted)
    for name in wanted:
        if name not in src.topics:
            raise SourceError(f"topic {name!r} is not in the bag; convertible topics: {listing}", src.path)
        if name not in convertible:
            raise SourceError(
                f"topic {name!r} has type {src.topics[name].msgtype}, which samllm does not convert; "
                f"convertible topics: {listing}",
                src.path,
            )
        if src.topics[name].count == 0:
            raise SourceError(f"topic {name!r} has no messages", src.path)
    return wanted


def _default_topics(src: BagSource | MultiBagSource, objects: list[str], odoms: list[str]) -> list[str]:
    """Every non-empty object-list topic, or when there is none, every non-empty odometry topic."""
    convertible = objects + odoms
    if not convertible:
        types = ", ".join(sorted({t.msgtype for t in src.topics.values()})) or "no topics"
        raise SourceError(
            "no topic of a convertible type (derived_object_msgs/ObjectArray, "
            "autoware(_auto)_perception_msgs/"
            f"TrackedObjects, nav_msgs/Odometry); the bag has {types}",
            src.path,
        )
    chosen = objects if objects else odoms
    for name in [n for n in chosen if src.topics[n].count == 0]:
        _warn(f"{src.path}: topic {name} ({src.topics[name].msgtype}) has no messages; skipped")
    chosen = [n for n in chosen if src.topics[n].count > 0]
    if not chosen:
        listing = ", ".join(f"{n} ({src.topics[n].msgtype})" for n in convertible) or "none"
        raise SourceError(f"every convertible topic is empty: {listing}", src.path)
    return chosen


def _groups(chosen: list[str], topics: dict[str, Topic]) -> list[list[str]]:
    """Object topics: one recording each; odometry topics: one recording holding them all."""
    objects = [[n] for n in chosen if topics[n].msgtype in M.OBJECT_TYPES]
    odoms = [n for n in chosen if topics[n].msgtype == M.ODOMETRY]
    return objects + ([odoms] if odoms else [])


def _recording_id(path: Path, names: list[str], n_groups: int, base: str | None, first: bool = False) -> str:
    """`base` for the first group, else the bag's name (or `base`), plus the topic when there are several."""
    if base and first:
        return base
    stem = base or (path.name[: -len(path.suffix)] if path.is_file() and path.suffix else path.name)
    if n_groups == 1:
        return stem
    slug = re.sub(r"[^A-Za-z0-9]+", "_", names[0] if len(names) == 1 else "odometry").strip("_")
    return f"{stem}_{slug}"


def _prepare(src: BagSource | MultiBagSource, t: Topic) -> _TopicState | None:
    dec = M.decoder_for(t.msgtype)
    if dec is None:
        return None
    st = _TopicState(t, dec, [], cdr=not src.ros1)
    try:
        st.cands = candidates(t.msgtype, t.fmt, t.definition, t.digest, src.ros1, src.distro)
    except DefinitionError as exc:
        st.failed = str(exc)
    return st


def _decode_all(src: BagSource | MultiBagSource, states: dict[str, _TopicState], use_log: bool) -> None:
    live = [n for n, st in states.items() if not st.failed]
    for name, log_ns, raw in src.messages(live):
        st = states[name]
        if st.failed:
            continue
        st.pending.append(raw)
        st.pending_log.append(log_ns)
        st.pending_bytes += len(raw)
        if st.pending_bytes >= BATCH_BYTES:
            _flush(st, use_log)
    for st in states.values():
        if st.pending and not st.failed:
            _flush(st, use_log)


def _choose_walker(st: _TopicState, first: list[bytes]) -> None:
    """The candidate definition that walks the most of the topic's first messages exactly."""
    errors, best, best_ok = [], None, 0
    for label, defs in st.cands:
        try:
            w = Walker(defs, st.topic.msgtype, st.decoder.paths, st.cdr)
        except WalkerError as exc:
            errors.append(f"{label}: {exc}")
            continue
        ok, err = 0, None
        for raw in first:
            try:
                w.walk_batch([raw])
                ok += 1
            except WalkerError as exc:
                err = err or exc
        if ok > best_ok:
            best, best_ok = w, ok
        if err is not None:
            errors.append(f"{label}: {err}")
        if ok == len(first):
            break
    if best is None:
        st.failed = "its messages do not match its definition (" + "; ".join(errors) + ")"
    st.walker = best


def _flush(st: _TopicState, use_log: bool) -> None:
    raws, logs = st.pending, np.asarray(st.pending_log, np.int64)
    st.pending, st.pending_log, st.pending_bytes = [], [], 0
    if st.walker is None:
        _choose_walker(st, raws[:50])
        if st.walker is None:
            return
    try:
        batch = st.walker.walk_batch(raws)
    except WalkerError:
        good = []
        for i, raw in enumerate(raws):
            try:
                st.walker.walk_batch([raw])
                good.append(i)
            except WalkerError:
                st.bad += 1
        if not good:
            return
        raws, logs = [raws[i] for i in good], logs[good]
        batch = st.walker.walk_batch(raws)
    header = st.decoder.stamps(batch)
    st.stamps.append(header)
    t_msg = logs if use_log else header
    if isinstance(st.decoder, M.TFDecoder):
        st.parts.append(st.decoder.decode(batch, t_msg, use_log))
    else:
        st.parts.append(st.decoder.decode(batch, t_msg))


def _check_stamps(path: Path, st: _TopicState, use_log: bool) -> None:
    if use_log or isinstance(st.decoder, M.TFDecoder):
        return
    s = np.concatenate(st.stamps) if st.stamps else np.zeros(0, np.int64)
    if len(s) and not s.any():
        raise SourceError(
            f"topic {st.topic.name}: every header stamp is zero (the sender does not fill them); "
            "convert with time_source='log' (--time-source log) to use the bag's receive times",
            path,
        )
    back = np.diff(s) < 0
    if back.any():
        _warn(
            f"{path}: topic {st.topic.name}: {int(back.sum())} of {len(s)} messages have a header stamp "
            f"earlier than the message before (largest step back {-np.diff(s).min() / 1e9:.3f} s); states "
            "were ordered "
            "by stamp (use time_source='log' for receive order)"
        )


def _concat(parts: list[dict], name: str) -> np.ndarray:
    return np.concatenate([p[name] for p in parts])


def _build(
    path: Path,
    src: BagSource | MultiBagSource,
    sts: list[_TopicState],
    graph: FrameGraph,
    road: Road | None,
    rate: float,
    max_gap: float,
    time_source: str,
    rid: str,
) -> Recording:
    """One Recording from decoded topics: states moved into the fixed frame, filtered, resampled, tabled."""
    use_log = time_source == "log"
    for st in sts:
        _check_stamps(path, st, use_log)
    odometry = isinstance(sts[0].decoder, M.OdometryDecoder)
    names = ", ".join(st.topic.name for st in sts)
    cols = _odometry_states(sts) if odometry else _object_states(sts[0])
    keys: list[str] = cols.pop("keys")
    frames: list[str] = cols.pop("frames")
    chain = _frame_chains(cols, frames, graph, names, path)
    keep = chain.valid & _plausible(cols, names, path)
    values = _fixed_frame_values(cols, chain)
    values = {k: v[keep] for k, v in values.items()}
    t0 = int(cols["t_ns"][keep].min()) if keep.any() else 0
    rs = resample(
        cols["key"][keep],
        cols["t_ns"][keep],
        values,
        rate,
        max_gap,
        t0,
        angles=("yaw",),
        nearest=("yaw_ok", "sign_unknown", "cls", "moved"),
    )
    if rs.duplicates:
        _warn(
            f"{path}: topic {names}: {rs.duplicates} states repeat the stamp of an earlier state of the same "
            "object; the later one was kept"
        )
    if not len(rs.frame):
        raise SourceError(f"topic {names}: no object state falls on the {rate:g} Hz frame grid", path)
    return _tables(
        path,
        src,
        rs,
        keys,
        rate,
        road,
        rid,
        t0,
        time_source,
        names,
        chain.target,
        [st.topic.msgtype for st in sts],
        odometry,
        cols["acc"] is not None,
    )


@dataclass
class _Chain:
    """Per state: the rotation (quaternion x, y, z, w) and translation (m) into the fixed frame, whether it
    moved (its frame is not fixed), whether a transform was found; and the fixed frame reached."""

    q: np.ndarray
    t: np.ndarray
    moved: np.ndarray
    valid: np.ndarray
    target: str


def _frame_chains(cols: dict, frames: list[str], graph: FrameGraph, names: str, path: Path) -> _Chain:
    """Identity for states in a fixed frame, else the transform chain to the topmost fixed frame.

    Raises:
        SourceError: a frame that no transform connects to a fixed frame, no transform near any stamp,
            or states in several fixed frames.
    """
    n = len(cols["key"])
    q_chain = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    t_chain = np.zeros((n, 3))
    moved = np.zeros(n, bool)
    valid = np.ones(n, bool)
    targets: dict[str, int] = {}
    for code in np.unique(cols["frame"]):
        fname = frames[code]
        sel = cols["frame"] == code
        edges, target = graph.chain(fname)
        if edges is None:
            raise _unresolved_frame(fname, target, graph, names, path)
        targets[target] = targets.get(target, 0) + int(sel.sum())
        if not edges:
            continue
        q, tr, ok = graph.to_fixed(edges, cols["t_ns"][sel])
        q_chain[sel], t_chain[sel], valid[sel] = q, tr, ok
        moved[sel] = True
        if not ok.any():
            chain = " -> ".join([fname] + [e.parent for e in edges])
            raise SourceError(
                f"missing transform: no transform {chain} within {graph.tolerance_ns / 1e9:g} s of any "
                "stamp of "
                f"topic {names} (transform samples from {edges[0].source} cover "
                f"{edges[0].t_ns[0] / 1e9:.3f}..{edges[0].t_ns[-1] / 1e9:.3f} s, the objects "
                f"{cols['t_ns'][sel].min() / 1e9:.3f}..{cols['t_ns'][sel].max() / 1e9:.3f} s)",
                path,
            )
    if len(targets) > 1:
        raise SourceError(
            f"topic {names} has states in several fixed frames ({', '.join(targets)}); convert "
            "them separately or publish the transform between them",
            path,
        )
    if not valid.all():
        _warn(
            f"{path}: topic {names}: {int((~valid).sum())} of {n} states have no transform into "
            f"{next(iter(targets))} within {graph.tolerance_ns / 1e9:g} s and were dropped"
        )
    return _Chain(q_chain, t_chain, moved, valid, next(iter(targets)))


def _unresolved_frame(fname: str, target: str, graph: FrameGraph, names: str, path: Path) -> SourceError:
    """The error for states in a frame that no transform connects to a fixed frame."""
    if not graph.edges:
        return SourceError(
            f"missing transform: topic {names} has states in frame {fname!r}, which is not a fixed frame "
            f"({', '.join(sorted(graph.fixed))}), and the bag has no /tf and no ego nav_msgs/Odometry "
            "to move them into one",
            path,
        )
    return SourceError(
        f"cannot resolve frame {fname!r} of topic {names}: it is not a fixed frame "
        f"({', '.join(sorted(graph.fixed))}) and no /tf transform or odometry child_frame_id connects it "
        f"to one (its transform chain ends at {target!r}); known frames: "
        f"{', '.join(sorted(set(graph.edges) | {e.parent for e in graph.edges.values()}))}",
        path,
    )


def _plausible(cols: dict, names: str, path: Path) -> np.ndarray:
    """States with finite kinematics within physical bounds (the others are dropped with a warning)."""
    # NaN/inf anywhere in a state's kinematics would reach the JSON of the MCAP as bare `nan` (invalid JSON);
    # speeds beyond any road vehicle's are sensor or encoding garbage. Both are dropped, as highD's NaNs
    # are refused.
    finite = np.isfinite(cols["pos"][:, :2]).all(axis=1) & np.isfinite(cols["vel"]).all(axis=1)
    finite &= np.isfinite(cols["quat"]).all(axis=1)
    if cols["acc"] is not None:
        finite &= np.isfinite(cols["acc"]).all(axis=1)
    if not finite.all():
        _warn(
            f"{path}: topic {names}: {int((~finite).sum())} states with non-finite positions, velocities, "
            "accelerations or orientations were dropped"
        )
    plausible = np.hypot(np.nan_to_num(cols["vel"][:, 0]), np.nan_to_num(cols["vel"][:, 1])) <= MAX_SPEED
    plausible &= np.abs(np.nan_to_num(cols["pos"][:, :2])).max(axis=1) <= MAX_POSITION
    if not (plausible | ~finite).all():
        _warn(
            f"{path}: topic {names}: {int((~plausible & finite).sum())} states beyond physical bounds "
            "(speed > "
            f"{MAX_SPEED:g} m/s or position beyond {MAX_POSITION:g} m) were dropped"
        )
    return finite & plausible


def _fixed_frame_values(cols: dict, chain: _Chain) -> dict[str, np.ndarray]:
    """Per-state values in the fixed frame (m, m/s, m/s^2, rad), as `resample` takes them."""
    n = len(cols["key"])
    pos = rotate(chain.q, cols["pos"]) + chain.t
    q = qmul(chain.q, cols["quat"])
    vel = np.c_[cols["vel"], np.zeros(n)]
    acc = np.c_[cols["acc"], np.zeros(n)] if cols["acc"] is not None else None
    # Twist in the object's own frame: its orientation in the fixed frame turns it into fixed axes.
    axes = q if cols["vel_body"] else chain.q
    vel = rotate(axes, vel)
    acc = rotate(axes, acc) if acc is not None else None
    return {
        "x": pos[:, 0],
        "y": pos[:, 1],
        "vx": vel[:, 0],
        "vy": vel[:, 1],
        "ax": acc[:, 0] if acc is not None else np.zeros(n),
        "ay": acc[:, 1] if acc is not None else np.zeros(n),
        "yaw": yaw(q),
        "yaw_ok": cols["yaw_ok"].astype(float),
        "sign_unknown": cols["sign_unknown"].astype(float),
        "length": cols["length"],
        "width": cols["width"],
        "cls": cols["cls"].astype(float),
        "moved": chain.moved.astype(float),
    }


def _object_states(st: _TopicState) -> dict:
    parts = st.parts
    cols: dict[str, Any] = {
        k: _concat(parts, k)
        for k in (
            "key",
            "t_ns",
            "frame",
            "pos",
            "quat",
            "yaw_ok",
            "sign_unknown",
            "vel",
            "acc",
            "length",
            "width",
            "cls",
        )
    }
    cols["keys"] = list(st.decoder.keys)
    cols["frames"] = list(st.decoder.frames)
    cols["vel_body"] = st.decoder.vel_body
    return cols


def _odometry_states(sts: list[_TopicState]) -> dict:
    out: dict[str, list] = {k: [] for k in ("key", "t_ns", "frame", "pos", "quat", "vel")}
    frames: dict[str, int] = {}
    for i, st in enumerate(sts):
        for p in st.parts:
            m = len(p["t_ns"])
            out["key"].append(np.full(m, i, np.int64))
            out["t_ns"].append(p["t_ns"])
            out["frame"].append(np.array([frames.setdefault(f, len(frames)) for f in p["parent"]], np.int64))
            for k in ("pos", "quat", "vel"):
                out[k].append(p[k])
    cols: dict[str, Any] = {k: np.concatenate(v) for k, v in out.items()}
    n = len(cols["key"])
    cols.update(
        keys=[st.topic.name for st in sts],
        frames=list(frames),
        vel_body=True,
        acc=None,
        yaw_ok=np.linalg.norm(cols["quat"], axis=1) > 0.5,
        sign_unknown=np.zeros(n, bool),
        length=np.full(n, np.nan),
        width=np.full(n, np.nan),
        cls=np.full(n, M.CLASSES.index("unknown"), np.int16),
    )
    return cols


def _tables(
    path: Path,
    src: BagSource | MultiBagSource,
    rs: Any,
    keys: list[str],
    rate: float,
    road: Road | None,
    rid: str,
    t0: int,
    time_source: str,
    names: str,
    fixed: str,
    msgtypes: list[str],
    odometry: bool,
    has_acc: bool,
) -> Recording:
    """The Recording of resampled states `rs`: agent ids, the road frame, headings, carriageways, sizes."""
    v = rs.values
    order, agent_of_seg, agent = _agent_ids(rs, keys)
    n_ag = len(order)
    moved = v["moved"] > 0.5
    k, heading, origin = _road_kinematics(v, agent, rate, moved, has_acc, road)
    psi, travel = _headings(k, v, agent, n_ag)
    road, agent_cw = _carriageways(road, heading, origin, travel, k["y"], agent, n_ag)
    cls = np.rint(v["cls"]).astype(np.int64)
    length, width = _sizes(v, cls, path, names, odometry)
    frame = rs.frame
    x_range = road.x_range or (float(np.floor(k["x"].min())), float(np.ceil(k["x"].max())))
    lanes = straight_road(
        rid, [(cw.id, cw.travel_direction, cw.markings) for cw in road.carriageways], x_range
    )
    states, agents = _states_agents(frame, agent, k, psi, length, width, cls, agent_cw)
    seg_index = _segment_index(rs.seg_key)
    mapping = [[int(agent_of_seg[s]), keys[int(rs.seg_key[s])], int(seg_index[s])] for s in order]
    extra = {
        "rosbag.topics": json.dumps(names.split(", ")),
        "rosbag.msgtypes": json.dumps(msgtypes),
        "rosbag.time_source": time_source,
        "rosbag.t0_ns": str(t0),
        "rosbag.fixed_frame": fixed,
        "rosbag.velocity": "derived from positions" if moved.any() else "message",
        "rosbag.agent_ids": json.dumps({"columns": ["agent_id", "source_id", "segment"], "rows": mapping}),
        "rosbag.road_frame": json.dumps({"heading_rad": heading, "origin": list(origin)}),
    }
    return build_recording(
        rid,
        states,
        agents,
        lanes,
        source=src.kind,
        source_path=str(path),
        frame_rate=rate,
        first_frame=0,
        lanes_inferred=road.inferred,
        # The bag clock at t = 0: MCAP outputs keep it, so they overlay the bag in Foxglove.
        meta={"time_origin_ns": int(t0)},
        extra_metadata=extra,
        where=str(path),
    )


def _states_agents(
    frame: np.ndarray,
    agent: np.ndarray,
    k: dict[str, np.ndarray],
    psi: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    cls: np.ndarray,
    agent_cw: np.ndarray,
) -> tuple[States, Agents]:
    """The rows and the agents (class: the most frequent; size: the median) for build_recording."""
    n_ag = len(agent_cw) - 1
    states = States(
        frame=frame,
        agent_id=agent,
        x=k["x"],
        y=k["y"],
        vx=k["vx"],
        vy=k["vy"],
        ax=k["ax"],
        ay=k["ay"],
        heading=psi,
        length=length,
        width=width,
        carriageway=agent_cw[agent],
    )
    cls_mode = _mode_per_agent(cls, agent, n_ag, len(M.CLASSES))
    return states, Agents(
        agent_id=np.arange(1, n_ag + 1),
        cls=[M.CLASSES[c] for c in cls_mode[1:]],
        length=_median_per_agent(length, agent, n_ag)[1:],
        width=_median_per_agent(width, agent, n_ag)[1:],
        driving_direction=agent_cw[1:],
        first_frame=_reduce(frame, agent, n_ag, np.minimum)[1:],
        last_frame=_reduce(frame, agent, n_ag, np.maximum)[1:],
    )


def _agent_ids(rs: Any, keys: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(segments in agent order, agent id of each segment, agent id of each row): agent ids 1..N in order
    of first frame, then source id, so they are stable for a given bag."""
    n_seg = len(rs.seg_key)
    first_frame = np.full(n_seg, np.iinfo(np.int64).max)
    np.minimum.at(first_frame, rs.seg, rs.frame)
    present = np.flatnonzero(first_frame < np.iinfo(np.int64).max)
    key_text = np.array([keys[k] for k in rs.seg_key[present]], dtype=object)
    order = present[np.lexsort((key_text, first_frame[present]))]
    agent_of_seg = np.zeros(n_seg, np.int64)
    agent_of_seg[order] = np.arange(1, len(order) + 1)
    return order, agent_of_seg, agent_of_seg[rs.seg]


def _road_kinematics(
    v: dict, agent: np.ndarray, rate: float, moved: np.ndarray, has_acc: bool, road: Road | None
) -> tuple[dict[str, np.ndarray], float, tuple[float, float]]:
    """Positions (m), velocities (m/s), accelerations (m/s^2) and yaw (rad) in the road frame (from the
    lanes file, or the inferred direction of travel), with the road's heading (rad) and origin (m)."""
    vx, vy, ax, ay = v["vx"], v["vy"], v["ax"], v["ay"]
    x, y, psi = v["x"], v["y"], v["yaw"]
    # Rows come sorted by segment then frame: derivatives first, while each agent's rows are together.
    if moved.any():
        # A twist measured in a moving (ego) frame is ambiguous; velocities come from the moved positions.
        dvx, dvy = track_derivative(x, agent, rate), track_derivative(y, agent, rate)
        vx, vy = np.where(moved, dvx, vx), np.where(moved, dvy, vy)
    derive_acc = moved if has_acc else np.ones(len(x), bool)
    if derive_acc.any():
        dax, day = track_derivative(vx, agent, rate), track_derivative(vy, agent, rate)
        ax, ay = np.where(derive_acc, dax, ax), np.where(derive_acc, day, ay)
    heading = road.heading if road is not None else road_heading(vx, vy)
    origin = road.origin if road is not None else (0.0, 0.0)
    if road is None and abs(heading) < MIN_ROAD_ROTATION:
        heading = 0.0
    if heading != 0.0 or origin != (0.0, 0.0):
        c, s = np.cos(heading), np.sin(heading)
        x, y = c * (x - origin[0]) + s * (y - origin[1]), -s * (x - origin[0]) + c * (y - origin[1])
        vx, vy = c * vx + s * vy, -s * vx + c * vy
        ax, ay = c * ax + s * ay, -s * ax + c * ay
        psi = psi - heading
    return {"x": x, "y": y, "vx": vx, "vy": vy, "ax": ax, "ay": ay, "psi": psi}, heading, origin


def _headings(
    k: dict[str, np.ndarray], v: dict, agent: np.ndarray, n_ag: int
) -> tuple[np.ndarray, np.ndarray]:
    """(heading per row in (-pi, pi] (rad), travel direction per agent: 1 along +x, -1 along -x).

    A box whose sign is unknown is turned to its velocity; a yaw that is not trusted is the velocity's
    direction, or the road's direction of travel below SLOW m/s.
    """
    vx, vy, psi = k["vx"], k["vy"], k["psi"]
    speed = np.hypot(vx, vy)
    vel_dir = np.arctan2(vy, vx)
    flip = (v["sign_unknown"] > 0.5) & (speed > SLOW) & (np.cos(psi - vel_dir) < 0)
    psi = np.where(flip, psi + np.pi, psi)
    psi = np.where(v["yaw_ok"] > 0.5, psi, vel_dir)
    # Carriageway per agent: the sign of its mean velocity along the road (1: towards -x, 2: towards +x).
    sum_vx = np.bincount(agent, weights=vx, minlength=n_ag + 1)
    travel = np.where(sum_vx >= 0, 1, -1)
    slow = (speed < SLOW) & (v["yaw_ok"] <= 0.5)
    psi = np.where(slow, np.where(travel[agent] > 0, 0.0, np.pi), psi)
    psi = np.angle(np.exp(1j * psi))
    return np.where(psi <= -np.pi, np.pi, psi), travel


def _carriageways(
    road: Road | None,
    heading: float,
    origin: tuple[float, float],
    travel: np.ndarray,
    y: np.ndarray,
    agent: np.ndarray,
    n_ag: int,
) -> tuple[Road, np.ndarray]:
    """(the road, inferred from the lateral positions when no lanes file was given; carriageway id per
    agent, index 0 unused)."""
    if road is None:
        cws = []
        for cid, td in ((1, -1), (2, 1)):
            ag = np.flatnonzero(travel == td)
            ag = ag[ag > 0]
            if len(ag):
                cws.append(Carriageway(cid, td, infer_carriageway_markings(y[np.isin(agent, ag)])))
        road = Road(heading, origin, None, cws, inferred=True)
    agent_cw = np.zeros(n_ag + 1, np.int64)
    by_dir: dict[int, list[Carriageway]] = {}
    for cw in road.carriageways:
        by_dir.setdefault(cw.travel_direction, []).append(cw)
    med_y = _median_per_agent(y, agent, n_ag)
    for td, cws in by_dir.items():
        ag = np.flatnonzero(travel == td)
        ag = ag[ag > 0]
        if len(cws) == 1:
            agent_cw[ag] = cws[0].id
        else:
            # Several carriageways in one direction: the one whose markings are nearest the agent.
            centre = np.array([(min(c.markings) + max(c.markings)) / 2 for c in cws])
            pick = np.argmin(np.abs(med_y[ag][:, None] - centre[None, :]), axis=1)
            agent_cw[ag] = np.array([c.id for c in cws])[pick]
    return road, agent_cw


def _sizes(v: dict, cls: np.ndarray, path: Path, names: str, odometry: bool) -> tuple[np.ndarray, np.ndarray]:
    """(length, width) per row (m): the message's where it is a positive finite size, else a default by class
    (warned for object lists: a box of length -3 or width 0 is no size, and was kept as one)."""
    length, width = v["length"].copy(), v["width"].copy()
    ok_l, ok_w = np.isfinite(length) & (length > 0), np.isfinite(width) & (width > 0)
    missing = ~ok_l | ~ok_w
    if missing.any():
        dl = np.array([DEFAULT_SIZE[c][0] for c in M.CLASSES])[cls]
        dw = np.array([DEFAULT_SIZE[c][1] for c in M.CLASSES])[cls]
        length = np.where(ok_l, length, dl)
        width = np.where(ok_w, width, dw)
        if not odometry:
            given = missing & (np.isfinite(v["length"]) | np.isfinite(v["width"]))
            _warn(
                f"{path}: topic {names}: {int(missing.sum())} states give no box size"
                + (f" ({int(given.sum())} a zero or negative one)" if given.any() else "")
                + "; class defaults were used"
            )
    return length, width


def _segment_index(seg_key: np.ndarray) -> np.ndarray:
    """0 for a source's first segment, 1 for its second, ... (segments are sorted by key then time)."""
    new = np.r_[True, seg_key[1:] != seg_key[:-1]]
    idx = np.arange(len(seg_key))
    return idx - np.maximum.accumulate(np.where(new, idx, 0))


def _reduce(values: np.ndarray, agent: np.ndarray, n: int, op: Any) -> np.ndarray:
    init = np.iinfo(np.int64).max if op is np.minimum else np.iinfo(np.int64).min
    out = np.full(n + 1, init, np.int64)
    op.at(out, agent, values)
    return out


def _median_per_agent(values: np.ndarray, agent: np.ndarray, n: int) -> np.ndarray:
    order = np.lexsort((values, agent))
    a, v = agent[order], values[order]
    counts = np.bincount(a, minlength=n + 1)
    starts = np.cumsum(counts) - counts
    out = np.zeros(n + 1)
    has = counts > 0
    lo = starts[has] + (counts[has] - 1) // 2
    hi = starts[has] + counts[has] // 2
    out[has] = (v[lo] + v[hi]) / 2
    return out


def _mode_per_agent(codes: np.ndarray, agent: np.ndarray, n: int, k: int) -> np.ndarray:
    table = np.zeros((n + 1, k), np.int64)
    np.add.at(table, (agent, codes), 1)
    return table.argmax(axis=1)
