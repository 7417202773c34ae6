"""`Recording`: one converted recording in the unified schema (meta row + tracks, agents, lanes tables)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from samllm import schema
from samllm.errors import SchemaError


@dataclass(repr=False)
class Recording:
    """A recording in the unified schema.

    Attributes:
        meta: the `recordings` row (recording_id, source, frame_rate (Hz), ...).
        tracks: Arrow table, schema `tracks`, sorted by frame then agent_id.
        agents: Arrow table, schema `agents`, sorted by agent_id.
        lanes: Arrow table, schema `lanes`, sorted by carriageway then lane_id.

    Used like a table of states: `len(rec)` is the number of track rows, `rec.to_pandas()` the tracks as a
    DataFrame, `rec.agent(7)` and `rec.window(10.0, 20.0)` smaller recordings (views of the same Arrow
    buffers where the row order allows), `repr(rec)` a one-line summary.
    """

    meta: dict[str, Any]
    tracks: pa.Table
    agents: pa.Table
    lanes: pa.Table
    extra_metadata: dict[str, str] = field(default_factory=dict)

    @property
    def recording_id(self) -> str:
        return str(self.meta["recording_id"])

    @property
    def frame_rate(self) -> float:
        return float(self.meta["frame_rate"])

    # ---- a pandas/pyarrow-like face -------------------------------------------------------------------

    def __len__(self) -> int:
        """Number of agent states (rows of `tracks`), like len() of a DataFrame."""
        return self.tracks.num_rows

    def __repr__(self) -> str:
        t = self.tracks.column("t")
        span = ""
        if self.tracks.num_rows:
            lo, hi = pc.min_max(t).values()
            span = f", t {lo.as_py():.2f}-{hi.as_py():.2f} s"
        return (
            f"Recording({self.recording_id!r}, source={self.meta.get('source')!r}, "
            f"{self.agents.num_rows} agents, {self.tracks.num_rows} states, {self.num_frames} frames at "
            f"{self.meta.get('frame_rate')} Hz{span}, {self.lanes.num_rows} lanes)"
        )

    @property
    def agent_ids(self) -> list[int]:
        """The agents' ids, in ascending order (the agents table's order)."""
        return self.agents.column("agent_id").to_pylist()

    def __iter__(self):
        """The recording one agent at a time (`Recording.agent` of each id, in id order)."""
        for agent_id in self.agent_ids:
            yield self.agent(agent_id)

    def scene_at(self, t: float) -> pa.Table:
        """Every agent's state in the frame nearest `t` (seconds, the recording's `t`): the tracks rows of
        that frame (a zero-copy slice).

        Raises:
            ValueError: `t` is not a finite number, or lies more than one frame outside the recording.
        """
        if not np.isfinite(t):
            raise ValueError(f"scene time must be finite seconds, got {t!r}")
        times = self.tracks.column("t").to_numpy()
        if not len(times) or t < times[0] - 1 / self.frame_rate or t > times[-1] + 1 / self.frame_rate:
            span = f"{times[0]:.2f}-{times[-1]:.2f} s" if len(times) else "no states"
            raise ValueError(f"recording {self.recording_id}: t = {t} s is outside its states ({span})")
        k = int(np.searchsorted(times, t))
        if k == len(times) or (k > 0 and t - times[k - 1] <= times[k] - t):
            k -= 1
        frame = self.tracks.column("frame").to_numpy()
        a = int(np.searchsorted(frame, frame[k], side="left"))
        b = int(np.searchsorted(frame, frame[k], side="right"))
        return self.tracks.slice(a, b - a)

    @property
    def num_frames(self) -> int:
        """Number of distinct frames holding at least one state."""
        return len(pc.unique(self.tracks.column("frame"))) if self.tracks.num_rows else 0

    def to_pandas(self, table: str = "tracks"):
        """One of the tables as a pandas DataFrame (`table`: "tracks", "agents" or "lanes"; needs pandas).

        Raises:
            ValueError: another table name.
        """
        tables = {"tracks": self.tracks, "agents": self.agents, "lanes": self.lanes}
        if table not in tables:
            raise ValueError(f"table must be one of {', '.join(tables)}, not {table!r}")
        from importlib.util import find_spec

        if find_spec("pandas") is None:
            from samllm.errors import SamllmError

            raise SamllmError(
                "Recording.to_pandas needs pandas, which samllm does not depend on: pip install pandas "
                "(or use to_arrow, which needs nothing more)"
            )
        return tables[table].to_pandas()

    def to_arrow(self, table: str = "tracks") -> pa.Table:
        """One of the tables ("tracks", "agents", "lanes") as the Arrow table itself (no copy)."""
        tables = {"tracks": self.tracks, "agents": self.agents, "lanes": self.lanes}
        if table not in tables:
            raise ValueError(f"table must be one of {', '.join(tables)}, not {table!r}")
        return tables[table]

    def agent(self, agent_id: int) -> Recording:
        """The recording of one agent: its states (in time order), its agents row, every lane.

        An agent's states are spread over the frames (tracks are sorted by frame, then agent), so they are
        gathered (a copy of that agent's rows only); lanes are shared.

        Raises:
            KeyError: no agent with this id.
        """
        ids = self.agents.column("agent_id").to_numpy()
        pos = int(np.searchsorted(ids, agent_id))
        if pos >= len(ids) or ids[pos] != agent_id:
            raise KeyError(
                f"recording {self.recording_id}: no agent {agent_id!r} (ids {ids[0] if len(ids) else '-'}"
                f"..{ids[-1] if len(ids) else '-'})"
            )
        rows = np.flatnonzero(self.tracks.column("agent_id").to_numpy() == agent_id)
        tracks = self.tracks.take(pa.array(rows)) if len(rows) != self.tracks.num_rows else self.tracks
        return Recording(self.meta, tracks, self.agents.slice(pos, 1), self.lanes, self.extra_metadata)

    def window(self, t0: float, t1: float) -> Recording:
        """The states with t0 <= t < t1 (seconds, the recording's `t`), the agents seen in them, every lane.

        Tracks are sorted by frame, so the window is one contiguous slice: a zero-copy view of the same
        Arrow buffers. The agents table keeps only the agents that appear (a small gather).

        Raises:
            ValueError: t1 < t0 or a bound that is not a finite number.
        """
        if not (np.isfinite(t0) and np.isfinite(t1)):
            raise ValueError(f"window bounds must be finite seconds, got {t0!r}, {t1!r}")
        if t1 < t0:
            raise ValueError(f"window end {t1} s is before its start {t0} s")
        t = self.tracks.column("t").to_numpy()
        a, b = int(np.searchsorted(t, t0, side="left")), int(np.searchsorted(t, t1, side="left"))
        tracks = self.tracks.slice(a, b - a)
        seen = pc.unique(tracks.column("agent_id"))
        agents = self.agents.filter(pc.is_in(self.agents.column("agent_id"), value_set=seen))
        return Recording(self.meta, tracks, agents, self.lanes, self.extra_metadata)

    def validated(self, where: str = "") -> Recording:
        """A copy with every table conformed to the schema and the invariants checked.

        Raises:
            SchemaError: the table, field and what is wrong.
        """
        schema.check_recording_id(self.meta.get("recording_id"), where)
        meta = schema.conform_record("recordings", self.meta, where)
        ctx0 = f"{where}: " if where else ""
        problem = schema.frame_rate_problem(meta["frame_rate"])
        if problem:
            raise SchemaError(f"{ctx0}recordings.frame_rate: {problem}")
        tracks = schema.conform("tracks", self.tracks, where)
        agents = schema.conform("agents", self.agents, where)
        lanes = schema.conform("lanes", self.lanes, where)
        ctx = f"{where}: " if where else ""
        frame = tracks.column("frame").to_numpy()
        agent = tracks.column("agent_id").to_numpy()
        if len(frame) > 1:
            order_ok = (np.diff(frame) > 0) | ((np.diff(frame) == 0) & (np.diff(agent) > 0))
            if not order_ok.all():
                bad = int(np.argmin(order_ok)) + 1
                raise SchemaError(
                    f"{ctx}tracks: rows must be sorted by frame then agent_id, unique; row {bad} breaks it "
                    f"(frame {frame[bad]}, agent {agent[bad]})"
                )
        if len(frame):
            # times on the recording clock: MCAP stamps are unsigned ns, so none may be negative or overflow
            t = tracks.column("t").to_numpy()
            if not (np.isfinite(t).all() and t.min() >= 0 and t.max() < schema.MAX_TIME_S):
                k = int(np.argmax(~np.isfinite(t) | (t < 0) | (t >= schema.MAX_TIME_S)))
                raise SchemaError(
                    f"{ctx}tracks: time t must be finite and in [0, {schema.MAX_TIME_S:.3g}) s; row {k} "
                    f"(frame {frame[k]}) has {t[k]:g} s (negative frames, or a frame rate far too small?)"
                )
        if tracks.num_rows == 0:
            raise SchemaError(f"{ctx}tracks: no rows (a recording without a single vehicle state)")
        _check_finite(tracks, "tracks", ctx)
        _check_finite(agents, "agents", ctx)
        _check_markings(lanes, ctx)
        ids = agents.column("agent_id").to_numpy()
        if len(ids) > 1 and not (np.diff(ids) > 0).all():
            raise SchemaError(f"{ctx}agents: agent_id must be sorted and unique")
        unknown = np.setdiff1d(np.unique(agent), ids)
        if len(unknown):
            raise SchemaError(f"{ctx}tracks: agent_id {unknown[0]} has no row in agents")
        _check_lane_refs(tracks, agents, lanes, ctx)
        return Recording(meta, tracks, agents, lanes, dict(self.extra_metadata))

    def equals(self, other: Recording) -> bool:
        """Exact equality of the meta row and the three tables' values (Arrow metadata ignored)."""
        return (
            self.meta == other.meta
            and self.tracks.equals(other.tracks)
            and self.agents.equals(other.agents)
            and self.lanes.equals(other.lanes)
        )


def _check_finite(table: pa.Table, name: str, ctx: str) -> None:
    """No NaN or infinity in a floating-point column (a missing value is null): NaN would be written into
    outputs that promise finite numbers (bare `NaN` in MCAP JSON, which JSON cannot hold)."""
    for f in table.schema:
        if not pa.types.is_floating(f.type):
            continue
        col = table.column(f.name)
        finite = pc.is_finite(col)  # null where the value is null
        if pc.any(pc.invert(finite)).as_py():
            k = int(np.argmax(~finite.fill_null(True).to_numpy(zero_copy_only=False)))
            raise SchemaError(
                f"{ctx}{name}: row {k}: {f.name} is {col[k].as_py()} (values must be finite numbers; a "
                "missing value is null)"
            )


#: At most this many points per lane marking: a 2M-point polyline would be re-sent in every /scene frame.
MAX_MARKING_POINTS = 10_000


def _check_markings(lanes: pa.Table, ctx: str) -> None:
    """Every marking polyline has as many x as y values, all finite, at least 2 and at most
    MAX_MARKING_POINTS points."""

    for side in ("left", "right"):
        xs, ys = lanes.column(f"{side}_marking_x"), lanes.column(f"{side}_marking_y")
        nx = pc.list_value_length(xs).fill_null(0).to_numpy(zero_copy_only=False)
        ny = pc.list_value_length(ys).fill_null(0).to_numpy(zero_copy_only=False)
        bad = (nx != ny) | (nx < 2) | (nx > MAX_MARKING_POINTS)
        if bad.any():
            k = int(np.argmax(bad))
            raise SchemaError(
                f"{ctx}lanes: row {k}: {side} marking has {nx[k]} x and {ny[k]} y values (need the same "
                f"number, 2 to {MAX_MARKING_POINTS})"
            )
        for col in (xs, ys):
            flat = pc.list_flatten(col).to_numpy(zero_copy_only=False)
            if len(flat) and not np.isfinite(flat.astype(float)).all():
                raise SchemaError(f"{ctx}lanes: {side} marking holds a value that is not a finite number")


def _check_lane_refs(tracks: pa.Table, agents: pa.Table, lanes: pa.Table, ctx: str) -> None:
    """Every lane a track row is on (lane_id > 0, on its agent's carriageway) is a row of lanes."""
    lane = tracks.column("lane_id").fill_null(0).to_numpy(zero_copy_only=False).astype(np.int64)
    on = lane > 0
    if not on.any():
        return
    ids = agents.column("agent_id").to_numpy()
    cw_of = agents.column("driving_direction").fill_null(0).to_numpy(zero_copy_only=False).astype(np.int64)
    row_cw = cw_of[np.searchsorted(ids, tracks.column("agent_id").to_numpy())]
    have = lanes.column("carriageway").to_numpy(zero_copy_only=False).astype(np.int64) * 65536 + lanes.column(
        "lane_id"
    ).to_numpy(zero_copy_only=False).astype(np.int64)
    want = row_cw[on] * 65536 + lane[on]
    missing = ~np.isin(want, have)
    if missing.any():
        k = int(np.flatnonzero(on)[int(np.argmax(missing))])
        raise SchemaError(
            f"{ctx}tracks: row {k} is on lane {lane[k]} of carriageway {row_cw[k]}, which the lanes table "
            f"does not have ({lanes.num_rows} lane(s))"
        )
