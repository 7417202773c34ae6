"""`replay`: predictions for a recording's samples or an online stream, written into an annotated MCAP."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from samllm import foxglove, schema
from samllm.errors import SamllmError, SourceError
from samllm.predictors.base import Prediction, Predictor
from samllm.recording import Recording
from samllm.replay import channels as ch
from samllm.replay.aligned import Aligned, align
from samllm.replay.queries import event_queries, stream_queries
from samllm.samples.config import SampleConfig
from samllm.samples.subset import evenly_spaced
from samllm.source_api import SourceTask
from samllm.store import channels
from samllm.store.atomic import atomic_file
from samllm.store.mcap_face import open_writer
from samllm.store.mcap_writer import time_origin_ns, write_recording_channels
from samllm.store.metadata import encode as encode_metadata
from samllm.trajectory import stack_at, to_map, truth_at
from samllm.version import __version__

PATH_STEP_S = 0.2  # map-frame trajectories in the output every 0.2 s


@dataclass
class ReplayResult:
    """What a replay did: output path, counts, timing, and the predictions aligned with the truth."""

    out: Path
    mode: str
    predictions: int
    stamps: int
    stats: dict[str, Any]
    predict_s: float
    total_s: float
    arrays: dict[str, Any]
    describe: dict[str, Any] = field(default_factory=dict)

    def evalset(self):
        """The evaluated predictions (those with a known future) as a samllm.evaluate.EvalSet."""
        from samllm.evaluate.metrics import EvalSet

        return EvalSet(name=self.describe.get("predictor") or "predictor", meta=self.describe, **self.arrays)


#: What a replay writes itself: left out when the input is an earlier replay (samllm.store.channels).
OWN_TOPIC_PREFIX = channels.REPLAY_TOPIC_PREFIX
OWN_METADATA = (channels.REPLAY_METADATA,)


class _Copier:
    """Copies every message and metadata record of the input MCAP into the output, unchanged, except the
    channels and metadata of an earlier replay (OWN_TOPIC_PREFIX, OWN_METADATA)."""

    def __init__(self, writer):
        self.writer = writer
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}

    def __call__(self, sch, chan, msg) -> None:
        if chan is None:  # a metadata record
            if msg.name not in OWN_METADATA:
                self.writer.add_metadata(msg.name, dict(msg.metadata))
            return
        if chan.topic.startswith(OWN_TOPIC_PREFIX):
            return
        cid = self.channel_ids.get(chan.id)
        if cid is None:
            if sch is not None and sch.id not in self.schema_ids:
                self.schema_ids[sch.id] = self.writer.register_schema(sch.name, sch.encoding, sch.data)
            cid = self.writer.register_channel(
                chan.topic,
                chan.message_encoding,
                self.schema_ids[sch.id] if sch is not None else 0,
                dict(chan.metadata),
            )
            self.channel_ids[chan.id] = cid
        self.writer.add_message(cid, msg.log_time, msg.data, msg.publish_time, msg.sequence)


class _TimeMerge:
    """A writer face that keeps the output in log-time order: the replay's own messages are held back
    (`add_message` before `start_input`) and written as the copied input reaches their log time, so a
    prediction at time t follows the input's messages at t. (Appending them after the whole recording
    made `mcap doctor --strict-message-order` fail and forced a streaming reader to buffer the file.)"""

    def __init__(self, writer):
        self.writer = writer
        self.pending: list[tuple[int, int, int, bytes, int, int]] = []
        self.holding = True
        self.next = 0

    def register_schema(self, *args, **kwargs) -> int:
        return self.writer.register_schema(*args, **kwargs)

    def register_channel(self, *args, **kwargs) -> int:
        return self.writer.register_channel(*args, **kwargs)

    def add_metadata(self, *args, **kwargs) -> None:
        self.writer.add_metadata(*args, **kwargs)

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        if self.holding:
            self.pending.append((log_time, len(self.pending), channel_id, data, publish_time, sequence))
            return
        self._write_before(log_time)
        self.writer.add_message(channel_id, log_time, data, publish_time, sequence)

    def start_input(self) -> None:
        """From now on messages are the input's: written at once, after the held ones that precede them."""
        self.pending.sort()
        self.holding = False

    def _write_before(self, log_time: int) -> None:
        while self.next < len(self.pending) and self.pending[self.next][0] < log_time:
            t, _, cid, data, pub, seq = self.pending[self.next]
            self.writer.add_message(cid, t, data, pub, seq)
            self.next += 1

    def flush(self) -> None:
        """Write the held messages later than every input message."""
        self._write_before(np.iinfo(np.int64).max)


def _is_converted_mcap(log: Path) -> bool:
    """A samllm MCAP (its channels are copied as they are), not a Parquet folder or a raw input."""
    from samllm.converters.detect import is_samllm_mcap

    return log.is_file() and is_samllm_mcap(log)


def _input_path(log: Path | SourceTask) -> Path | None:
    """The file or folder the replayed recording is read from (a task's own path; None for a task that
    reads a description of several files, as a highD recording's)."""
    if isinstance(log, SourceTask):
        return log.input if isinstance(log.input, Path) else None
    return Path(log)


def _load(log: Path | SourceTask) -> Recording:
    """The recording to replay (a samllm MCAP, a Parquet folder or a raw recording converted on the fly; or
    the one recording of a source's task, samllm.sources.plan)."""
    from samllm.sources import load_recording, load_task

    if not isinstance(log, SourceTask):
        return load_recording(Path(log))
    recs = list(load_task(log))
    if len(recs) != 1:
        raise SourceError(f"holds {len(recs)} recordings; replay reads one at a time", _input_path(log))
    return recs[0]


def _file_state(path: Path) -> tuple[int, int, int] | None:
    """(inode, size, mtime ns) of a file input, to tell that it did not change between two passes."""
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_size, st.st_mtime_ns) if path.is_file() else None


def _copy_input(log: Path | None, rec: Recording, writer, seen: tuple[int, int, int] | None = None) -> None:
    """The input's channels into `writer`: copied unchanged, in log-time order, from a samllm MCAP (a
    second, raw pass: no decoding; its CRCs were checked by the first pass, so they are not checked again
    unless the file changed in between, which is refused), or written from the tables."""
    if log is None or not _is_converted_mcap(log):
        write_recording_channels(writer, rec)
        return
    from samllm.store.mcap_limits import budget
    from samllm.store.mcap_reader import open_reader

    if seen is None or _file_state(log) != seen:
        raise SourceError("the input changed while it was being replayed; replay it again", log)
    copier = _Copier(writer)
    try:
        with budget(log), open(log, "rb") as fh:
            if _file_state(log) != seen:
                raise SourceError("the input changed while it was being replayed; replay it again", log)
            reader = open_reader(fh, validate_crcs=False)
            for m in reader.iter_metadata():
                copier(None, None, m)
            for sch, chan, msg in reader.iter_messages(log_time_order=True):
                copier(sch, chan, msg)
    except SourceError:
        raise
    except Exception as exc:  # the file was read once already; it changed or is damaged after its tables
        raise SourceError(f"cannot copy the input's messages ({type(exc).__name__}: {exc})", log) from None


def replay(
    log: Path | SourceTask,
    out: Path,
    predictor: Predictor,
    mode: str = "events",
    every: float = 0.4,
    batch_size: int = 32,
    cfg: SampleConfig | None = None,
    limit: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    predictions_only: bool = False,
) -> ReplayResult:
    """Replay `log` through `predictor` into the MCAP file `out` (written atomically).

    Args:
        log: a samllm MCAP or Parquet folder, or a raw recording of any source (converted on the fly), or
            one SourceTask of samllm.sources.plan (one recording of a folder or dataset).
        out: output `.mcap`: every input channel unchanged plus /samllm/prediction, /samllm/prediction/scene,
            /samllm/reasoning, /samllm/metrics and a `samllm.replay` metadata record.
        predictor: see samllm.predictors.get_predictor.
        mode: "events" (the dataset's samples) or "stream" (each visible vehicle every `every` s, past only).
        batch_size: samples per predictor call.
        cfg: sample windows (SampleConfig defaults).
        limit: predict at most this many samples, evenly spaced over the time-sorted queries (a quick look,
            CI); the same limit picks the same samples for every predictor.
        progress: called as progress(done_since_last_call, total) after each batch.
        predictions_only: write only samllm's channels and metadata records, not a copy of the input's
            channels: a small file to open beside the input in Foxglove (both on the input's clock).
    """
    t_start = time.perf_counter()
    if mode not in ("events", "stream"):
        raise SamllmError(f"unknown replay mode {mode!r}: use events or stream")
    if mode == "stream" and not every > 0:
        raise SamllmError(f"--every must be positive, got {every}")
    cfg = _default_config(predictor) if cfg is None else cfg
    predictor.use_grid(cfg.grid)
    with atomic_file(Path(out)) as tmp:
        path = _input_path(log)
        seen = None if path is None else _file_state(path)
        rec = _load(log)
        inputs, truth, stats = _queries(rec, mode, every, cfg, limit)
        rows = inputs.to_pylist()
        if progress is not None:
            progress(0, len(rows))  # the total before the first (possibly minutes-long) batch
        t_pred = time.perf_counter()
        from samllm.predictors.ordering import predict_in_order

        # in the predictor's batch order (the LLM: sorted by prompt length), back in query order
        preds: list[Prediction] = predict_in_order(predictor, rows, batch_size, progress)
        predict_s = time.perf_counter() - t_pred
        desc = predictor.describe()
        if inputs.column("sample_id").to_pylist() != truth.column("sample_id").to_pylist():
            raise SamllmError("internal: ground truth is not aligned with the queries")
        aligned = align(truth, preds, cfg.grid.eval_times())
        with open_writer(Path(tmp)) as writer:
            merge = _TimeMerge(writer)
            _write_predictions(merge, rec, inputs, truth, preds, aligned, desc, mode, every, cfg, stats)
            merge.start_input()
            if not predictions_only:
                _copy_input(path, rec, merge, seen)
            merge.flush()
    arrays = _result_arrays(aligned, preds, inputs.column("sample_id").to_pylist())
    stamps = len(np.unique(inputs.column("t_ins").to_numpy()))
    return ReplayResult(
        Path(out), mode, len(preds), stamps, stats, predict_s, time.perf_counter() - t_start, arrays, desc
    )


def _default_config(predictor: Predictor) -> SampleConfig:
    """An adapter's own grid (and SAM variant) by default, so its answers are decoded at their times."""
    grid = predictor.trained_grid
    if grid is None:
        return SampleConfig()
    return SampleConfig(
        history_s=grid.history_s,
        history_step_s=grid.history_step_s,
        gap_s=grid.gap_s,
        horizon_s=grid.horizon_s,
        sam_model=getattr(predictor, "sam_model", SampleConfig.sam_model),
    )


def _queries(
    rec: Recording, mode: str, every: float, cfg: SampleConfig, limit: int | None
) -> tuple[pa.Table, pa.Table, dict]:
    """(inputs, truth, stats) of the replay, sorted by time then agent, at most `limit` of them."""
    inputs, truth, stats = event_queries(rec, cfg) if mode == "events" else stream_queries(rec, every, cfg)
    order = np.lexsort((inputs.column("agent_id").to_numpy(), inputs.column("t_ins").to_numpy()))
    # evenly spaced over time (events keep their class mix; a stream keeps its time coverage)
    order = order[evenly_spaced(len(order), limit)]
    return inputs.take(pa.array(order)), truth.take(pa.array(order)), stats


def _result_arrays(al: Aligned, preds: list[Prediction], sample_ids: list[str]) -> dict[str, Any]:
    """The evaluated predictions (known future) as EvalSet fields (ReplayResult.arrays)."""
    e = al.evaluated
    return {
        "true_intention": al.intent_true[e],
        "pred_intention": al.intent_pred[e],
        "pred_xy": al.pred_eval[e],
        "true_xy": al.true_eval[e],
        "latency_s": np.array([p.latency_s for p in preds], dtype=float)[e],
        "tokens": np.array([p.tokens for p in preds], dtype=float)[e],
        "parse_ok": np.array([p.parse_ok for p in preds], dtype=bool)[e],
        "sam_params": al.sam[e],
        "sample_ids": [s for s, k in zip(sample_ids, e, strict=True) if k],
    }


def _replay_paths(inputs: pa.Table, truth: pa.Table, preds: list[Prediction], cfg: SampleConfig) -> ch.Paths:
    """Predicted and true paths in the map frame every PATH_STEP_S over gap + horizon."""
    ox, oy = inputs.column("origin_x").to_numpy(), inputs.column("origin_y").to_numpy()
    yaw = inputs.column("yaw").to_numpy()
    path_t = np.round(np.arange(0.0, cfg.gap_s + cfg.horizon_s + 1e-9, PATH_STEP_S), 6)
    pred_path = stack_at(preds, path_t)
    true_path = truth_at(truth, path_t)
    px, py = to_map(pred_path[..., 0], pred_path[..., 1], ox, oy, yaw)
    tx, ty = to_map(true_path[..., 0], true_path[..., 1], ox, oy, yaw)
    return ch.Paths(path_t, px, py, tx, ty, ox, oy, yaw)


def _replay_metadata(desc: dict, mode: str, every: float, cfg: SampleConfig, stats: dict, n: int) -> dict:
    """The `samllm.replay` record: every value JSON (samllm.store.metadata), none plain text."""
    return {
        "predictor": str(desc.get("predictor")),
        "model": desc.get("model"),
        "adapter": str(desc["adapter"]) if desc.get("adapter") else None,
        "adapter_sha256": desc.get("adapter_sha256"),
        "format": desc.get("format"),
        "config": desc.get("config"),
        "mode": mode,
        "every_s": every if mode == "stream" else None,
        "sample_config": cfg.to_dict(),
        "schema_version": schema.version(),
        "samllm_version": __version__,
        "queries": stats,
        "predictions": n,
    }


def _write_predictions(writer, rec, inputs, truth, preds, al: Aligned, desc, mode, every, cfg, stats) -> None:
    """The replay channels (`channels.REPLAY_CHANNELS`) and the replay metadata record, one message per
    stamp and channel (the reasoning log: one per prediction with a chain of thought)."""
    t0 = inputs.column("t_ins").to_numpy()
    agent = inputs.column("agent_id").to_numpy()
    paths = _replay_paths(inputs, truth, preds, cfg)
    stamps, stamp_of = np.unique(t0, return_inverse=True)
    ns = time_origin_ns(rec) + np.round(stamps * 1e9).astype(np.int64)  # on the source's clock, as the input
    parse_ok = np.array([p.parse_ok for p in preds], dtype=bool)
    metrics = ch.running_metrics(
        stamp_of, len(stamps), al.evaluated, al.correct, al.lat_err, al.lon_err, ~parse_ok, al.eval_t
    )
    lifetime = int(round((every if mode == "stream" else cfg.horizon_s) * 1e9))
    ids = inputs.column("sample_id")
    texts = ch.prediction_texts(rec.recording_id, ids, agent, t0, preds, desc, paths, al)
    entities = ch.scene_texts(ns[stamp_of], agent, lifetime, paths, al.intent_pred, preds)
    logs = ch.log_messages(ns[stamp_of], agent, preds)

    meta = _replay_metadata(desc, mode, every, cfg, stats, len(preds))
    writer.add_metadata(channels.REPLAY_METADATA, encode_metadata(meta))
    c_pred = channels.PREDICTION.register(writer)
    c_scene = channels.PREDICTION_SCENE.register(writer)
    # Only predictors that explain themselves (the LLM) get a /samllm/reasoning channel: Foxglove lists an
    # empty registered channel as a topic with no messages.
    c_log = channels.REASONING.register(writer) if any(m is not None for m in logs) else None
    c_met = channels.METRICS.register(writer)
    order = np.argsort(stamp_of, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(stamp_of, minlength=len(stamps)))]
    for s in range(len(stamps)):
        tns = int(ns[s])
        ts = foxglove.time_json(tns)
        idx = order[bounds[s] : bounds[s + 1]].tolist()
        c_pred.write(tns, f'{{"timestamp":{ts},"predictions":[{",".join(texts[i] for i in idx)}]}}', s)
        c_scene.write(tns, foxglove.scene_update_text(",".join(entities[i] for i in idx)), s)
        for i in idx:
            if logs[i] is not None and c_log is not None:
                c_log.write(tns, logs[i])
        c_met.write(tns, {"timestamp": json.loads(ts), **metrics[s]}, s)
