"""Running a predictor over a dataset's samples: what `samllm predict` does, as a library call."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from samllm.errors import SamllmError, SourceError
from samllm.predictors import get_predictor
from samllm.predictors.base import Prediction
from samllm.predictors.table import write_predictions
from samllm.timegrid import TimeGrid


def samples_path(dataset: str | Path) -> Path:
    p = Path(dataset)
    if p.is_dir():
        p = p / "samples.parquet"
    if not p.is_file():
        raise SourceError(
            "samples table not found (expected a `samllm dataset` folder or samples.parquet)", p
        )
    return p


def read_samples(dataset: str | Path, columns: list[str] | None = None) -> pa.Table:
    """The samples table of a `samllm dataset` folder (or its samples.parquet), optionally only `columns`.

    Raises:
        SourceError: no such table, not a Parquet file (a CSV named samples.parquet), or a column missing.
    """
    p = samples_path(dataset)
    try:
        return pq.read_table(p, columns=columns)
    except (OSError, pa.ArrowException, KeyError, ValueError) as exc:
        raise SourceError(f"not a samples table written by `samllm dataset` ({str(exc)[:200]})", p) from None


def dataset_grid(dataset: str | Path) -> TimeGrid:
    """The time grid a dataset's samples were cut on (its stats.json; the default when it has none).

    Raises:
        SourceError: stats.json exists but is not readable JSON.
    """
    import json

    p = Path(dataset)
    stats_path = (p if p.is_dir() else p.parent) / "stats.json"
    if not stats_path.is_file():
        return TimeGrid()
    try:
        stats = json.loads(stats_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SourceError(f"not readable JSON ({exc})", stats_path) from None
    if not isinstance(stats, dict):
        raise SourceError("not a samllm dataset stats file", stats_path)
    return TimeGrid.from_dict(stats.get("time_grid") or stats.get("config"), str(stats_path))


def load_samples(dataset: str | Path, split: str | None = "test", limit: int | None = None) -> list[dict]:
    """Rows of the samples table (dicts), optionally of one split; with `limit`, at most that many, evenly
    spaced over the split (`samllm.samples.subset.evenly_spaced`, as replay's `--limit`).

    Raises:
        SourceError: no table, or no row in that split.
    """
    path = samples_path(dataset)
    table = read_samples(path)
    if split not in (None, "all"):
        if "split" not in table.column_names:
            raise SourceError("samples table has no 'split' column", path, column="split")
        import pyarrow.compute as pc

        table = table.filter(pc.equal(table["split"], split))
    if limit is not None:
        from samllm.samples.subset import evenly_spaced

        table = table.take(pa.array(evenly_spaced(table.num_rows, limit)))
    if table.num_rows == 0:
        raise SourceError(f"no samples in split {split!r}", path, column="split")
    return table.to_pylist()


def summarize(preds: list[Prediction], rows: list[dict]) -> dict:
    """Counts and means a user wants to see after a run (accuracy when rows carry labels)."""
    out = {
        "samples": len(preds),
        "parse_ok": int(sum(p.parse_ok for p in preds)),
        "parse_rate": float(np.mean([p.parse_ok for p in preds])) if preds else None,
        "retried": int(sum(p.attempts > 1 for p in preds)),
        "tokens_mean": float(np.mean([p.tokens for p in preds])) if preds else None,
        "latency_ms_mean": 1000 * float(np.mean([p.latency_s for p in preds])) if preds else None,
    }
    labels = [r.get("intention") for r in rows]
    if preds and all(v is not None for v in labels):
        out["intention_acc"] = float(
            np.mean([p.intention == int(v) for p, v in zip(preds, labels, strict=True) if v is not None])
        )
    return out


def run_predict(
    dataset: str | Path,
    predictor: str,
    out: str | Path,
    split: str = "test",
    limit: int | None = None,
    train_split: str = "train",
    save_mlp: str | Path | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    chunk: int = 64,
    **opts,
) -> dict:
    """Predict every sample of `split` with `predictor`, write the predictions Parquet, return a summary.

    For "mlp" without `model_path`, the model is fitted on the dataset's `train_split` first (seconds).
    Samples go to the predictor `chunk` at a time; `on_progress(n_done, total)` is called after each chunk
    with the samples it predicted (the convention of `samllm.replay.replay`'s progress).
    """
    from samllm.store.paths import refuse_overlap

    refuse_overlap(Path(out), [samples_path(dataset)])
    rows = load_samples(dataset, split, limit)
    if predictor == "mlp" and "model_path" not in opts:
        opts["train_samples"] = load_samples(dataset, train_split)
    try:
        p = get_predictor(predictor, **opts)
    except TypeError as exc:  # an option the predictor does not take
        raise SamllmError(f"predictor {predictor!r}: {exc}") from exc
    p.use_grid(dataset_grid(dataset))
    if save_mlp is not None:
        if predictor != "mlp":
            raise SamllmError("--save-mlp is only for the mlp predictor")
        from samllm.predictors.mlp import MLPPredictor

        assert isinstance(p, MLPPredictor)
        p.save(save_mlp)
    t0 = time.perf_counter()
    from samllm.predictors.ordering import predict_in_order

    # in the predictor's batch order (the LLM: sorted by prompt length), back in the samples' order
    preds: list[Prediction] = predict_in_order(p, rows, chunk, on_progress)
    wall = time.perf_counter() - t0
    write_predictions(out, preds, p.name, p.describe())
    summary = summarize(preds, rows)
    summary.update(
        predictor=p.name,
        split=split,
        wall_s=wall,
        out=str(out),
        samples_per_min=60 * len(preds) / wall if wall > 0 else None,
    )
    return summary
