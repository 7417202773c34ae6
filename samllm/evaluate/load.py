"""Load predictions for evaluation: from replay MCAP files, or from prediction Parquets joined with the
dataset's ground truth (`--against DATASET`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from samllm.errors import SourceError, SourceNotFound
from samllm.evaluate.metrics import EvalSet
from samllm.store.channels import PREDICTION, REPLAY_METADATA
from samllm.store.metadata import decode as decode_metadata
from samllm.timegrid import TimeGrid
from samllm.trajectory import truth_at
from samllm.vocab import SAM_PARAMS


def _sizes(texts: list[str | None]) -> tuple[np.ndarray, np.ndarray]:
    from samllm.prompts.sizes import output_size

    chars = np.full(len(texts), np.nan)
    nums = np.full(len(texts), np.nan)
    for i, t in enumerate(texts):
        if t:
            s = output_size(t)
            chars[i], nums[i] = s["characters"], s["numbers"]
    return chars, nums


def replay_predictions(path: Path) -> tuple[dict[str, dict], list[dict]]:
    """(metadata records by name, every prediction item of /samllm/prediction in file order) of a replay
    MCAP, read once; from_replay and samllm.results.load_predictions share it.

    Raises:
        SourceError: no such file, a damaged one, or not a samllm replay (no samllm.replay record).
    """
    from samllm import jsontext
    from samllm.store.mcap_limits import budget
    from samllm.store.mcap_reader import open_reader

    path = Path(path)
    if not path.is_file():
        raise SourceNotFound("file not found", path)
    rows: list[dict] = []
    meta: dict = {}
    try:
        with budget(path), open(path, "rb") as fh:
            reader = open_reader(fh)
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            for _s, _c, msg in reader.iter_messages(topics=[PREDICTION.topic]):
                body = jsontext.loads(msg.data, path, what=f"{PREDICTION.topic} message")
                items = body.get("predictions") if isinstance(body, dict) else None
                if not isinstance(items, list) or not all(isinstance(p, dict) for p in items):
                    raise SourceError(f"{PREDICTION.topic} message: expected predictions as objects", path)
                rows.extend(items)
    except SourceError:
        raise
    except Exception as exc:  # the mcap library raises its own types for damaged files
        raise SourceError(f"cannot read replay MCAP ({type(exc).__name__}: {exc})", path) from None
    if REPLAY_METADATA not in meta:
        raise SourceError(f"not a samllm replay file (no {REPLAY_METADATA!r} metadata record)", path)
    return meta, rows


def from_replay(path: Path) -> EvalSet:
    """The evaluated predictions of a replay MCAP (those whose future the recording holds).

    Raises:
        SourceError: not a replay file (no /samllm/prediction channel), or a damaged file.
    """
    path = Path(path)
    meta, every = replay_predictions(path)
    rows = [p for p in every if p.get("eval")]
    rep = decode_metadata(meta[REPLAY_METADATA])  # every value JSON (plain text in older files)
    try:
        return _replay_set(path, rows, rep)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise SourceError(
            f"/samllm/prediction rows are not samllm's ({type(exc).__name__}: {exc})", path
        ) from None


def _sam_of(row: dict) -> list[float]:
    """W, D, v0, dvx of a prediction item (NaN when not SAM): flat `sam_<k>` (schema v4), or the nested
    `sam_params` object of replays written before."""
    if "sam_params" in row:
        p = row["sam_params"]
        return [p[k] for k in SAM_PARAMS] if p else [np.nan] * 4
    return [np.nan if row[f"sam_{k}"] is None else row[f"sam_{k}"] for k in SAM_PARAMS]


def _latency_s(row: dict) -> float:
    """Latency of a prediction item in s: `latency_s` (schema v4), or `latency_ms` in replays before."""
    return float(row["latency_s"]) if "latency_s" in row else float(row["latency_ms"]) / 1000


def _replay_set(path: Path, rows: list, rep: dict) -> EvalSet:
    """The EvalSet of a replay's prediction rows (raises KeyError/TypeError/ValueError on foreign rows)."""

    grid = TimeGrid.from_dict(
        rep["sample_config"] if "sample_config" in rep else None, "samllm.replay sample_config"
    )
    times = grid.eval_times()

    def arr(key: str) -> np.ndarray:
        return np.array(
            [[np.nan if v is None else v for v in r["eval"][key]] for r in rows], dtype=float
        ).reshape(len(rows), len(times))

    pred_xy = np.stack([arr("pred_x"), arr("pred_y")], axis=-1)
    true_xy = np.stack([arr("true_x"), arr("true_y")], axis=-1)
    chars, nums = _sizes([r.get("raw_text") for r in rows])
    sam = np.array([_sam_of(r) for r in rows], dtype=float).reshape(-1, 4)
    return EvalSet(
        name=str(rep.get("predictor", path.stem)),
        true_intention=np.array([r["true_intention"] for r in rows], dtype=np.int64),
        pred_intention=np.array(
            [-1 if r["intention"] is None else r["intention"] for r in rows], dtype=np.int64
        ),
        pred_xy=pred_xy,
        true_xy=true_xy,
        latency_s=np.array([_latency_s(r) for r in rows], dtype=float),
        tokens=np.array([r["tokens"] for r in rows], dtype=float),
        parse_ok=np.array([r["parse_ok"] for r in rows], dtype=bool),
        sam_params=sam,
        output_chars=chars,
        output_numbers=nums,
        sample_ids=[r["sample_id"] for r in rows],
        times=tuple(float(v) for v in times),
        meta={k: rep[k] for k in ("predictor", "model", "adapter_sha256", "format", "mode") if k in rep},
    )


def _is_list_of_numbers(t: pa.DataType) -> bool:
    return (pa.types.is_list(t) or pa.types.is_large_list(t)) and (
        pa.types.is_floating(t.value_type) or pa.types.is_integer(t.value_type)
    )


def _is_number(t: pa.DataType) -> bool:
    return pa.types.is_floating(t) or pa.types.is_integer(t)


#: What each column evaluate reads must hold (a crafted table: sample_id an object, intention 2**70).
_COLUMN_KINDS = {
    "sample_id": (pa.types.is_string, "text"),
    "intention": (pa.types.is_integer, "an integer"),
    "gt_t": (_is_list_of_numbers, "a list of numbers"),
    "gt_x": (_is_list_of_numbers, "a list of numbers"),
    "gt_y": (_is_list_of_numbers, "a list of numbers"),
    "traj_t": (_is_list_of_numbers, "a list of numbers"),
    "traj_x": (_is_list_of_numbers, "a list of numbers"),
    "traj_y": (_is_list_of_numbers, "a list of numbers"),
    "latency_s": (_is_number, "a number"),
    "tokens": (_is_number, "a number"),
    "parse_ok": (pa.types.is_boolean, "true/false"),
}


def _check_kinds(t: pa.Table, path: Path) -> None:
    """Every column evaluate reads has the kind it needs, intentions are 0, 1, 2 (or null), sample ids are
    unique: a SourceError naming the column otherwise."""
    for col in t.column_names:
        if col in _COLUMN_KINDS:
            ok, what = _COLUMN_KINDS[col]
            if not ok(t.schema.field(col).type):
                raise SourceError(f"column {col!r} holds {t.schema.field(col).type}, not {what}", path)
    if "intention" in t.column_names:
        v = t.column("intention").drop_null().to_numpy()
        bad = v[(v < 0) | (v > 2)] if len(v) else v
        if len(bad):
            raise SourceError(f"column 'intention' holds {bad[0]} (0 keep, 1 left, 2 right)", path)
    if "sample_id" in t.column_names and t.column("sample_id").null_count:
        raise SourceError("column 'sample_id' has a null", path)


def _history(truth: pa.Table) -> np.ndarray | None:
    """Each row's (k, 2) history positions (target frame, m) as an object array, when the table has them."""
    if not {"hist_x", "hist_y"} <= set(truth.column_names):
        return None
    out = np.empty(truth.num_rows, dtype=object)
    for i, (x, y) in enumerate(
        zip(truth.column("hist_x").to_pylist(), truth.column("hist_y").to_pylist(), strict=True)
    ):
        out[i] = np.column_stack([x or [], y or []]).astype(float) if x and y and len(x) == len(y) else None
    return out


def load_samples(against: Path) -> pa.Table:
    """The samples table of a dataset folder (samples.parquet) or file."""
    against = Path(against)
    path = against / "samples.parquet" if against.is_dir() else against
    if not path.is_file():
        raise SourceError("no samples.parquet (give the dataset folder written by `samllm dataset`)", against)
    try:
        names = pq.read_schema(path).names
        sam = [f"sam_{k}" for k in SAM_PARAMS if f"sam_{k}" in names]
        hist = [c for c in ("hist_x", "hist_y") if c in names]
        t = pq.read_table(path, columns=["sample_id", "intention", "gt_t", "gt_x", "gt_y", *sam, *hist])
    except (OSError, pa.ArrowException, KeyError) as exc:
        raise SourceError(
            f"not a samples table written by `samllm dataset` ({str(exc)[:200]})", path
        ) from None
    _check_kinds(t, path)
    return t


def from_predictions(path: Path, samples: pa.Table, grid: TimeGrid | None = None) -> EvalSet:
    """A prediction Parquet (`samllm predict`) joined on sample_id with the dataset's ground truth.

    Raises:
        SourceError: unreadable file, or prediction sample ids missing from the dataset.
    """
    path = Path(path)
    try:
        t = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise SourceError(f"cannot read predictions: {exc}", path) from None
    for col in ("sample_id", "intention", "traj_t", "traj_x", "traj_y", "latency_s", "tokens", "parse_ok"):
        if col not in t.column_names:
            raise SourceError(f"not a predictions table: missing column {col!r}", path)
    _check_kinds(t, path)
    ids = t.column("sample_id").to_pylist()
    pos = {s: i for i, s in enumerate(samples.column("sample_id").to_pylist())}
    missing = [s for s in ids if s not in pos]
    if missing:
        raise SourceError(
            f"{len(missing)} prediction(s) not in the dataset given with --against, e.g. {missing[0]!r}", path
        )
    truth = samples.take(pa.array([pos[s] for s in ids]))
    eval_t = (grid or TimeGrid()).eval_times()
    true_xy = truth_at(truth, eval_t)
    pred_xy = np.full_like(true_xy, np.nan)
    for i, (tt, xx, yy) in enumerate(
        zip(
            t.column("traj_t").to_pylist(),
            t.column("traj_x").to_pylist(),
            t.column("traj_y").to_pylist(),
            strict=True,
        )
    ):
        if tt:
            pred_xy[i, :, 0] = np.interp(eval_t, tt, xx, left=np.nan, right=np.nan)
            pred_xy[i, :, 1] = np.interp(eval_t, tt, yy, left=np.nan, right=np.nan)
    texts = t.column("raw_text").to_pylist() if "raw_text" in t.column_names else [None] * t.num_rows
    chars, nums = _sizes(texts)
    sam = None
    if "sam_W" in t.column_names:
        sam = np.stack(
            [t.column(f"sam_{k}").to_numpy(zero_copy_only=False).astype(float) for k in SAM_PARAMS], axis=1
        )
    name = t.column("predictor")[0].as_py() if "predictor" in t.column_names and t.num_rows else path.stem
    return EvalSet(
        name=name,
        true_intention=truth.column("intention").fill_null(-1).to_numpy().astype(np.int64),
        pred_intention=t.column("intention").fill_null(-1).to_numpy().astype(np.int64),
        pred_xy=pred_xy,
        true_xy=true_xy,
        latency_s=t.column("latency_s").to_numpy().astype(float),
        tokens=t.column("tokens").to_numpy().astype(float),
        parse_ok=t.column("parse_ok").to_numpy(zero_copy_only=False).astype(bool),
        sam_params=sam,
        output_chars=chars,
        output_numbers=nums,
        sample_ids=ids,
        times=tuple(float(v) for v in eval_t),
        hist_xy=_history(truth),
        true_sam=(
            np.stack(
                [truth.column(f"sam_{k}").to_numpy(zero_copy_only=False).astype(float) for k in SAM_PARAMS], 1
            )
            if all(f"sam_{k}" in truth.column_names for k in SAM_PARAMS)
            else None
        ),
    )


def load_any(path: Path, against: Path | None = None) -> EvalSet:
    """A replay MCAP, or a prediction Parquet (then `against` names the dataset)."""
    path = Path(path)
    if path.suffix == ".mcap":
        return from_replay(path)
    if against is None:
        raise SourceError(
            "a prediction Parquet needs --against DATASET (the folder written by samllm dataset)", path
        )
    from samllm.predictors.run import dataset_grid

    return from_predictions(path, load_samples(against), dataset_grid(against))
