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

from samllm import __version__, foxglove, schema
from samllm.errors import SamllmError, SourceError
from samllm.predictors.base import Prediction, Predictor
from samllm.recording import Recording
from samllm.replay import channels as ch
from samllm.replay.queries import event_queries, stream_queries
from samllm.samples.config import SampleConfig
from samllm.store.atomic import atomic_file
from samllm.store.mcap_writer import CHUNK_SIZE, register_json_channel, write_recording_channels
from samllm.trajectory import EVAL_TIMES, stack_at, to_map, truth_at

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


def load_log(log: Path) -> tuple[Recording, Path | None]:
    """The recording to replay and, when it is a samllm MCAP file, that file (its channels are copied)."""
    from samllm.converters.detect import detect, iter_recordings

    log = Path(log)
    kind = detect(log)
    if kind == "converted" and log.is_file():
        from samllm.store.mcap_reader import read_mcap

        return read_mcap(log), log
    recs = iter_recordings(log)
    rec = next(recs)
    if next(recs, None) is not None:
        raise SourceError("holds several recordings; replay one at a time (name its prefix, e.g. data/01)", log)
    return rec, None


def replay(
    log: Path,
    out: Path,
    predictor: Predictor,
    mode: str = "events",
    every: float = 0.4,
    batch_size: int = 32,
    cfg: SampleConfig | None = None,
    limit: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ReplayResult:
    """Replay `log` through `predictor` into the MCAP file `out` (written atomically).

    Args:
        log: a samllm MCAP or Parquet folder, or a raw highD recording (converted on the fly).
        out: output `.mcap`: every input channel unchanged plus /samllm/prediction, /samllm/prediction/scene,
            /samllm/reasoning, /samllm/metrics and a `samllm.replay` metadata record.
        predictor: see samllm.predictors.get_predictor.
        mode: "events" (the dataset's samples) or "stream" (each visible vehicle every `every` s, past only).
        batch_size: samples per predictor call.
        cfg: sample windows (SampleConfig defaults).
        limit: predict at most this many samples (the first ones in time), for quick looks and CI.
        progress: called as progress(done_since_last_call, total) after each batch.
    """
    t_start = time.perf_counter()
    if mode not in ("events", "stream"):
        raise SamllmError(f"unknown replay mode {mode!r}: use events or stream")
    if mode == "stream" and not every > 0:
        raise SamllmError(f"--every must be positive, got {every}")
    cfg = cfg or SampleConfig()
    rec, source_mcap = load_log(log)
    inputs, truth, stats = event_queries(rec, cfg) if mode == "events" else stream_queries(rec, every, cfg)
    order = np.lexsort((inputs.column("agent_id").to_numpy(), inputs.column("t_ins").to_numpy()))
    if limit is not None:
        order = order[:limit]
    inputs, truth = inputs.take(pa.array(order)), truth.take(pa.array(order))
    rows = inputs.to_pylist()
    t_pred = time.perf_counter()
    preds: list[Prediction] = []
    for i in range(0, len(rows), batch_size):
        batch = rows[i : i + batch_size]
        got = predictor.predict(batch)
        if len(got) != len(batch):
            raise SamllmError(f"predictor {predictor.name} returned {len(got)} predictions for {len(batch)} samples")
        preds.extend(got)
        if progress is not None:
            progress(len(batch), len(rows))
    predict_s = time.perf_counter() - t_pred
    desc = predictor.describe()

    ids = inputs.column("sample_id").to_pylist()
    if ids != truth.column("sample_id").to_pylist():
        raise SamllmError("internal: ground truth is not aligned with the queries")
    times = np.asarray(EVAL_TIMES)
    pred_eval = stack_at(preds, times)
    true_eval = truth_at(truth, times)
    intent_true = truth.column("intention").fill_null(-1).to_numpy().astype(np.int64)
    intent_pred = np.array([-1 if p.intention is None else int(p.intention) for p in preds], dtype=np.int64)
    evaluated = np.isfinite(true_eval).all(axis=(1, 2)) & (intent_true >= 0)
    sam = np.array([[p.sam_params[k] for k in ("W", "D", "v0", "dvx")] if p.sam_params else [np.nan] * 4
                    for p in preds], dtype=float).reshape(-1, 4)  # fmt: skip
    arrays = dict(
        true_intention=intent_true[evaluated],
        pred_intention=intent_pred[evaluated],
        pred_xy=pred_eval[evaluated],
        true_xy=true_eval[evaluated],
        latency_s=np.array([p.latency_s for p in preds])[evaluated],
        tokens=np.array([p.tokens for p in preds])[evaluated],
        parse_ok=np.array([p.parse_ok for p in preds])[evaluated],
        sam_params=sam[evaluated],
        sample_ids=[s for s, e in zip(ids, evaluated, strict=True) if e],
    )
    _write(out, rec, source_mcap, inputs, preds, pred_eval, true_eval, intent_true, intent_pred, evaluated,
           truth, desc, mode, every, cfg, stats)  # fmt: skip
    t0 = inputs.column("t_ins").to_numpy()
    return ReplayResult(Path(out), mode, len(preds), int(len(np.unique(t0))), stats, predict_s,
                        time.perf_counter() - t_start, arrays, desc)  # fmt: skip


def _copy_channels(writer, source: Path) -> None:
    """Every channel, message and metadata record of `source`, unchanged (CRC-checked while reading)."""
    from samllm.store.mcap_reader import open_reader

    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    with open(source, "rb") as fh:
        reader = open_reader(fh)
        for m in reader.iter_metadata():
            writer.add_metadata(m.name, dict(m.metadata))
        for sch, chan, msg in reader.iter_messages(log_time_order=False):
            if chan.id not in channel_ids:
                if sch is not None and sch.id not in schema_ids:
                    schema_ids[sch.id] = writer.register_schema(sch.name, sch.encoding, sch.data)
                channel_ids[chan.id] = writer.register_channel(
                    chan.topic, chan.message_encoding, schema_ids.get(sch.id, 0) if sch else 0, dict(chan.metadata)
                )
            writer.add_message(channel_ids[chan.id], msg.log_time, msg.data, msg.publish_time, msg.sequence)


def _write(out, rec, source_mcap, inputs, preds, pred_eval, true_eval, intent_true, intent_pred, evaluated,
           truth, desc, mode, every, cfg, stats) -> None:  # fmt: skip
    from mcap.writer import CompressionType, IndexType, Writer

    n = len(preds)
    t0 = inputs.column("t_ins").to_numpy()
    agent = inputs.column("agent_id").to_numpy()
    ox, oy = inputs.column("origin_x").to_numpy(), inputs.column("origin_y").to_numpy()
    yaw = inputs.column("yaw").to_numpy()
    path_t = np.round(np.arange(0.0, cfg.gap_s + cfg.horizon_s + 1e-9, PATH_STEP_S), 6)
    pred_path = stack_at(preds, path_t)
    has_path = np.isfinite(pred_path).all(axis=(1, 2))
    px, py = to_map(pred_path[..., 0], pred_path[..., 1], ox, oy, yaw)
    true_path = truth_at(truth, path_t)
    has_truth = np.isfinite(true_path).all(axis=(1, 2))
    tx, ty = to_map(true_path[..., 0], true_path[..., 1], ox, oy, yaw)
    lat_err = pred_eval[..., 1] - true_eval[..., 1]
    lon_err = pred_eval[..., 0] - true_eval[..., 0]
    pred_pts = ch.point_texts(np.nan_to_num(px), np.nan_to_num(py), 0.3) if n else []
    true_pts = ch.point_texts(np.nan_to_num(tx), np.nan_to_num(ty), 0.2) if n else []
    stamps, stamp_of = np.unique(t0, return_inverse=True)
    ns = np.round(stamps * 1e9).astype(np.int64)
    metrics = ch.running_metrics(stamp_of, len(stamps), evaluated, intent_pred == intent_true, lat_err, lon_err,
                                 np.array([not p.parse_ok for p in preds], dtype=bool))  # fmt: skip
    lifetime = int(round((every if mode == "stream" else cfg.horizon_s) * 1e9))
    r3 = lambda a: np.round(a, 3).tolist()  # noqa: E731
    path_t_list = path_t.tolist()
    times = list(EVAL_TIMES)

    with atomic_file(Path(out)) as tmp, open(tmp, "wb") as fh:
        writer = Writer(fh, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD, index_types=IndexType.ALL,
                        enable_crcs=True, enable_data_crcs=True)  # fmt: skip
        writer.start(profile="", library=f"samllm {__version__}")
        if source_mcap is not None:
            _copy_channels(writer, source_mcap)
        else:
            write_recording_channels(writer, rec)
        writer.add_metadata("samllm.replay", {
            "predictor": str(desc.get("predictor")), "model": json.dumps(desc.get("model")),
            "adapter": json.dumps(desc.get("adapter")), "adapter_sha256": json.dumps(desc.get("adapter_sha256")),
            "format": json.dumps(desc.get("format")), "config": json.dumps(desc.get("config"), default=str),
            "mode": mode, "every_s": json.dumps(every if mode == "stream" else None),
            "sample_config": json.dumps(cfg.to_dict()), "schema_version": str(schema.version()),
            "samllm_version": __version__, "queries": json.dumps(stats, default=str),
        })  # fmt: skip
        c_pred = register_json_channel(writer, "/samllm/prediction", "samllm.Predictions", ch.schema_text("samllm_prediction"))
        c_scene = register_json_channel(writer, "/samllm/prediction/scene", "foxglove.SceneUpdate",
                                        foxglove.schema_text("SceneUpdate"))  # fmt: skip
        c_log = register_json_channel(writer, "/samllm/reasoning", "foxglove.Log", foxglove.schema_text("Log"))
        c_met = register_json_channel(writer, "/samllm/metrics", "samllm.Metrics", ch.schema_text("samllm_metrics"))
        bounds = np.r_[0, np.cumsum(np.bincount(stamp_of, minlength=len(stamps)))]
        order = np.argsort(stamp_of, kind="stable")
        for s in range(len(stamps)):
            tns = int(ns[s])
            ts = foxglove.time_json(tns)
            items, entities = [], []
            for i in order[bounds[s] : bounds[s + 1]]:
                p = preds[i]
                it = p.intention if p.intention is not None else None
                ev = bool(evaluated[i]) or bool(has_truth[i])
                items.append({
                    "sample_id": p.sample_id, "recording_id": rec.recording_id, "agent_id": int(agent[i]),
                    "t0": float(t0[i]), "predictor": desc.get("predictor"), "model": desc.get("model"),
                    "adapter_sha256": desc.get("adapter_sha256"), "format": desc.get("format"),
                    "intention": it, "intention_label": ch.INTENTION_LABELS[it] if it is not None else None,
                    "probs": dict(zip(ch.INTENTION_LABELS, map(float, p.probs), strict=True)) if p.probs else None,
                    "representation": p.representation,
                    "sam_params": {k: float(v) for k, v in p.sam_params.items()} if p.sam_params else None,
                    "points": r3(np.asarray(p.points)) if p.points is not None else None,
                    "target_frame": {"origin_x": float(ox[i]), "origin_y": float(oy[i]), "yaw": float(yaw[i])},
                    "trajectory": {"t": path_t_list, "x": r3(px[i]), "y": r3(py[i])} if has_path[i] else None,
                    "ground_truth": {"t": path_t_list, "x": r3(tx[i]), "y": r3(ty[i])} if has_truth[i] else None,
                    "true_intention": int(intent_true[i]) if intent_true[i] >= 0 else None,
                    "eval": {
                        "t": times, "pred_x": _nulls(pred_eval[i, :, 0]), "pred_y": _nulls(pred_eval[i, :, 1]),
                        "true_x": r3(true_eval[i, :, 0]), "true_y": r3(true_eval[i, :, 1]),
                        "lat_err": _nulls(lat_err[i]), "lon_err": _nulls(lon_err[i]),
                    } if ev and evaluated[i] else None,
                    "thought": p.thought, "raw_text": p.raw_text, "latency_ms": float(p.latency_s * 1000),
                    "tokens": int(p.tokens), "parse_ok": bool(p.parse_ok), "parse_reason": p.parse_reason,
                    "attempts": int(getattr(p, "attempts", 1)),
                })  # fmt: skip
                label = f"{int(agent[i])}: {ch.INTENTION_LABELS[it] if it is not None else 'unparsed'}"
                if p.probs:
                    label += f" {max(p.probs):.2f}"
                lx, ly = float(ox[i]), float(oy[i])
                entities.append(ch.scene_entity(ts, int(agent[i]), lifetime, pred_pts[i] if has_path[i] else None,
                                                true_pts[i] if has_truth[i] else None,
                                                it if it is not None else 3, label, lx, ly))  # fmt: skip
                if p.thought:
                    writer.add_message(c_log, tns, ch.log_message(ts, int(agent[i]), p.thought), tns)
            body = json.dumps({"timestamp": json.loads(ts), "predictions": items}, separators=(",", ":"), allow_nan=False)
            writer.add_message(c_pred, tns, body.encode(), tns, sequence=s)
            writer.add_message(c_scene, tns, f'{{"deletions":[],"entities":[{",".join(entities)}]}}'.encode(), tns, s)
            met = {"timestamp": json.loads(ts), **metrics[s]}
            writer.add_message(c_met, tns, json.dumps(met, separators=(",", ":")).encode(), tns, sequence=s)
        writer.finish()


def _nulls(a: np.ndarray) -> list[float | None]:
    return [None if not np.isfinite(v) else round(float(v), 4) for v in a]
