"""`samllm dataset`: recordings -> samples table (Parquet) + training JSONL per answer format, split by
recording (or by vehicle when there are too few recordings), plus stats and the SAM fit report."""

from __future__ import annotations

import hashlib
import json
import re
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from samllm import sam, schema
from samllm.errors import SamllmError, SourceError
from samllm.prompts import answer_text, build_messages, size_report, thought_lines, user_text
from samllm.prompts.formats import format_names
from samllm.recording import Recording
from samllm.samples.build import build_recording_samples
from samllm.samples.config import SampleConfig
from samllm.timegrid import TimeGrid
from samllm.vocab import INTENTION_NAMES

if TYPE_CHECKING:
    from samllm.converters.lcllm import ImportedScenes

SPLITS = ("train", "val", "test")
#: What a dataset folder holds (write_dataset replaces the folder as a whole).
DATASET_FILES = ("samples.parquet", "jsonl", "stats.json")
DEFAULT_FRACTIONS = (0.8, 0.1, 0.1)
MIN_RECORDINGS_FOR_RECORDING_SPLIT = 3


def open_inputs(path: Path) -> tuple[int, Iterator[Recording]]:
    """(number of recordings, lazy iterator over them) at `path`: anything `samllm convert` reads (raw
    highD folder/prefix, ROS bag, converted Parquet folder or .mcap) or a folder of converted recordings
    (subfolders with recording.json, or .mcap files, as `samllm convert` writes them).

    Raises:
        SourceError: nothing readable there.
    """
    from samllm.sources import open_recordings

    try:
        opened = open_recordings(Path(path))
    except SourceError as exc:
        raise SourceError(
            f"{exc.reason}; samllm dataset also reads a folder of converted recordings", exc.path
        ) from None
    return len(opened), iter(opened)


def _unit_hash(*parts: object) -> float:
    """A stable number in [0, 1) from the parts (independent of Python's hash seed)."""
    h = hashlib.blake2b("|".join(map(str, parts)).encode(), digest_size=8).digest()
    return int.from_bytes(h, "big") / 2**64


def assign_splits(
    table: pa.Table,
    seed: int = 0,
    by: str = "auto",
    fractions: tuple[float, float, float] = DEFAULT_FRACTIONS,
) -> tuple[pa.Table, str]:
    """Add the `split` column (train/val/test), deterministically from `seed`.

    by="recording": whole recordings go to one split (recordings ordered by a seeded hash, then cut by
    `fractions`, at least one recording per split). by="agent": each vehicle of each recording goes to
    one split by a seeded hash. by="auto": recording when there are at least 3 recordings, else agent.
    Either way one vehicle is never on two sides.

    Returns:
        (table with split, the `by` actually used)
    """
    rids = table.column("recording_id").to_pylist()
    uniq = sorted(set(rids))
    if by == "auto":
        by = "recording" if len(uniq) >= MIN_RECORDINGS_FOR_RECORDING_SPLIT else "agent"
    cuts = np.cumsum(fractions) / np.sum(fractions)
    if by == "recording":
        order = sorted(uniq, key=lambda r: _unit_hash(seed, r))
        n = len(order)
        n_val = max(1, int(round(n * (cuts[1] - cuts[0])))) if n >= 3 else 0
        n_test = max(1, int(round(n * (1 - cuts[1])))) if n >= 3 else 0
        n_train = n - n_val - n_test
        which = {
            r: SPLITS[0] if i < n_train else SPLITS[1] if i < n_train + n_val else SPLITS[2]
            for i, r in enumerate(order)
        }
        split = [which[r] for r in rids]
    elif by == "agent":
        agents = table.column("agent_id").to_pylist()
        split = [
            SPLITS[int(np.searchsorted(cuts, _unit_hash(seed, r, a), side="right"))]
            for r, a in zip(rids, agents, strict=True)
        ]
    else:
        raise SamllmError(f"split_by must be auto, recording or agent, got {by!r}")
    return table.append_column("split", pa.array(split, pa.string())), by


def add_texts(
    table: pa.Table, prompt_style: str = "samllm", lenient: bool = False, grid: TimeGrid | None = None
) -> pa.Table:
    """Add `prompt` (user message in `prompt_style`), `thought` and `answer_<fmt>` for every format, the
    answers written for the samples' time grid `grid` (default: samllm.timegrid.DEFAULT).

    With `lenient`, a row that lacks what a format needs (imported scenes: no 20-point truth, a failed SAM
    fit) gets a null answer in that format; otherwise that is an error (samllm's own samples have all).
    """
    rows = table.to_pylist()
    prompt, thought = [], []
    answers: dict[str, list[str | None]] = {f: [] for f in format_names()}
    for row in rows:
        prompt.append(user_text(row, prompt_style))
        feats, behavior = thought_lines(row, int(row["intention"]))
        thought.append(f"Notable features: {feats}\nPotential behavior: {behavior}")
        for f in format_names():
            try:
                answers[f].append(answer_text(row, f, grid))
            except SamllmError:
                if not lenient:
                    raise
                answers[f].append(None)
    table = table.append_column("prompt", pa.array(prompt, pa.string()))
    table = table.append_column("thought", pa.array(thought, pa.string()))
    for f in format_names():
        table = table.append_column(f"answer_{f}", pa.array(answers[f], pa.string()))
    return table


def fit_report(table: pa.Table, models: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Fit every SAM model to every lane-change sample and summarise the lateral fit RMSE (m).

    Figures are given for the held-out samples (val + test; all samples when there are none) and for all;
    `best` is the model with the lowest mean held-out RMSE.
    """
    models = models or tuple(sam.MODELS)
    lc = table.filter(pc.greater(table.column("intention"), 0))
    out: dict[str, Any] = {"lane_change_samples": lc.num_rows, "models": {}}
    if lc.num_rows == 0:
        out["best"] = None
        return out
    k = len(lc.column("gt_t")[0].as_py())
    t = np.asarray(lc.column("gt_t")[0].as_py())
    gy = pc.list_flatten(lc.column("gt_y")).to_numpy().reshape(-1, k)
    gx = pc.list_flatten(lc.column("gt_x")).to_numpy().reshape(-1, k)
    held = (
        np.isin(np.asarray(lc.column("split").to_pylist()), ["val", "test"])
        if "split" in lc.column_names
        else None
    )
    if held is None or not held.any():
        held = np.ones(lc.num_rows, dtype=bool)
    for m in models:
        res = sam.fit(m, t, gy, gx, lc.column("vx").to_numpy())
        r = res.rmse
        out["models"][m] = {
            "held_out_mean_rmse_m": float(np.mean(r[held])),
            "held_out_median_rmse_m": float(np.median(r[held])),
            "held_out_p90_rmse_m": float(np.percentile(r[held], 90)),
            "all_mean_rmse_m": float(np.mean(r)),
            "mean_rmse_x_m": float(np.mean(res.rmse_x)),
            "success_rate": float(np.mean(res.success)),
            "held_out_samples": int(held.sum()),
        }
    out["best"] = min(out["models"], key=lambda m: out["models"][m]["held_out_mean_rmse_m"])
    return out


def build_dataset(
    recordings: Iterable[Recording],
    cfg: SampleConfig | None = None,
    split_by: str = "auto",
    fractions: tuple[float, float, float] = DEFAULT_FRACTIONS,
    progress: Callable[[Iterator], Iterator] | None = None,
    with_fit_report: bool = False,
    prompt_style: str = "samllm",
) -> tuple[pa.Table, dict[str, Any]]:
    """Samples of all recordings with splits, texts and SAM fits; returns (table, stats).

    Args:
        recordings: the recordings, best a lazy iterator (see open_inputs): each is sampled and released.
        cfg: sampling configuration (its seed also drives the split).
        split_by, fractions: see assign_splits.
        progress: wraps the iteration over recordings (e.g. a progress bar).
        with_fit_report: add the comparison of every SAM model (fit_report) to the stats.
        prompt_style: wording of the prompts (samllm.prompts.PROMPT_STYLES).
    """
    cfg = cfg or SampleConfig()
    it = iter(recordings) if progress is None else progress(iter(recordings))
    sampled = [build_recording_samples(rec, cfg) for rec in it]
    return combine_samples(sampled, cfg, split_by, fractions, with_fit_report, prompt_style)


def combine_samples(
    sampled: list[tuple[pa.Table, dict[str, Any]]],
    cfg: SampleConfig,
    split_by: str = "auto",
    fractions: tuple[float, float, float] = DEFAULT_FRACTIONS,
    with_fit_report: bool = False,
    prompt_style: str = "samllm",
) -> tuple[pa.Table, dict[str, Any]]:
    """The dataset from each recording's (samples, stats) (build_recording_samples), in input order: sorted,
    split, texts added, stats. Nothing here depends on where or in which order the recordings were sampled
    (samllm.engine runs that part on workers): same recordings and seed, same table."""
    tables = [t for t, _ in sampled]
    per_rec = [st for _, st in sampled]
    if not tables:
        raise SamllmError("no recordings to build samples from")
    table = pa.concat_tables(tables, promote_options="default")
    table = table.sort_by([("recording_id", "ascending"), ("agent_id", "ascending"), ("t_ins", "ascending")])
    table, used = assign_splits(table, cfg.seed, split_by, fractions)
    table = add_texts(table, prompt_style, grid=cfg.grid)
    table = schema.conform("samples", table)
    dropped: Counter = Counter()
    for st in per_rec:
        dropped.update(st["dropped"])
    labels = table.column("intention").to_numpy()
    splits = np.asarray(table.column("split").to_pylist())
    stats: dict[str, Any] = {
        "config": cfg.to_dict(),
        "time_grid": cfg.grid.to_dict(),
        "sam_model": cfg.sam_model,
        "prompt_style": prompt_style,
        "split_by": used,
        "recordings": len(per_rec),
        "samples": int(table.num_rows),
        "by_intention": {n: int((labels == i).sum()) for i, n in enumerate(INTENTION_NAMES)},
        "by_split": {
            s: {n: int(((labels == i) & (splits == s)).sum()) for i, n in enumerate(INTENTION_NAMES)}
            for s in SPLITS
        },
        "dropped": dict(sorted(dropped.items())),
        "per_recording": per_rec,
        "output_size": size_report(
            {f: table.column(f"answer_{f}").to_pylist() for f in format_names()}, labels.tolist()
        ),
    }
    lc_rmse = table.filter(pc.greater(table.column("intention"), 0)).column("sam_rmse").to_numpy()
    stats["sam_fit"] = {
        "mean_rmse_m": float(lc_rmse.mean()) if len(lc_rmse) else None,
        "max_rmse_m": float(lc_rmse.max()) if len(lc_rmse) else None,
    }
    if with_fit_report:
        stats["fit_report"] = fit_report(table)
    return table, stats


def jsonl_record(
    row: dict[str, Any], fmt: str, prompt_style: str = "samllm", grid: TimeGrid | None = None
) -> dict[str, Any]:
    """One training line: ids, label, prompt style and the chat messages of format `fmt` on `grid`."""
    return {
        "sample_id": row["sample_id"],
        "recording_id": row["recording_id"],
        "agent_id": row["agent_id"],
        "t_ins": row["t_ins"],
        "intention": row["intention"],
        "format": fmt,
        "prompt_style": prompt_style,
        "messages": build_messages(row, fmt, prompt_style, grid),
    }


def write_dataset(table: pa.Table, stats: dict[str, Any], outdir: Path) -> dict[str, Path]:
    """Write OUTDIR/samples.parquet, OUTDIR/jsonl/<fmt>/{train,val,test}.jsonl and OUTDIR/stats.json as one
    result: all of them into a temporary folder that then replaces OUTDIR, so an interrupt or a failure
    leaves the previous dataset or none, never a mix of two runs. An OUTDIR holding other files is refused.
    Returns the paths written.

    The JSONL messages use the prompt style recorded in stats["prompt_style"] (default samllm); a row with
    no answer in a format (imported scenes) is left out of that format's files."""
    from samllm.store.atomic import atomic_dir
    from samllm.store.paths import refuse_foreign, refuse_foreign_tree

    prompt_style = stats.get("prompt_style", "samllm")
    grid = TimeGrid.from_dict(stats.get("time_grid"), "stats time_grid")
    outdir = Path(outdir)
    refuse_foreign(outdir, DATASET_FILES)
    # and inside jsonl/: a user's file there would go with the old dataset
    ours = {"samples.parquet", "stats.json", "jsonl"}
    ours |= {f"jsonl/{fmt}" for fmt in format_names()}
    ours |= {f"jsonl/{fmt}/{split}.jsonl" for fmt in format_names() for split in SPLITS}
    refuse_foreign_tree(outdir, ours)
    rows = table.to_pylist()
    with atomic_dir(outdir) as tmp:
        pq.write_table(table, tmp / "samples.parquet", compression="zstd")
        for fmt in format_names():
            (tmp / "jsonl" / fmt).mkdir(parents=True)
            for split in SPLITS:
                with open(tmp / "jsonl" / fmt / f"{split}.jsonl", "w", encoding="utf-8") as fh:
                    for row in rows:
                        if row["split"] == split and row.get(f"answer_{fmt}") is not None:
                            fh.write(
                                json.dumps(jsonl_record(row, fmt, prompt_style, grid), ensure_ascii=False)
                                + "\n"
                            )
        (tmp / "stats.json").write_text(json.dumps(stats, indent=2) + "\n", encoding="utf-8")
    written = {"samples": outdir / "samples.parquet", "stats": outdir / "stats.json"}
    written.update(
        {
            f"{fmt}/{split}": outdir / "jsonl" / fmt / f"{split}.jsonl"
            for fmt in format_names()
            for split in SPLITS
        }
    )
    return written


def _split_from_name(path: Path) -> str | None:
    """train/val/test when the file name says so (LC-LLM's files: llama_train_..., llama_val_...)."""
    parts = set(re.split(r"[^a-z]+", path.stem.lower()))
    found = [
        s
        for s, names in (("train", {"train"}), ("val", {"val", "valid", "validation"}), ("test", {"test"}))
        if parts & names
    ]
    return found[0] if len(found) == 1 else None


def import_lcllm(
    path: Path,
    recording_id: str | None = None,
    split: str = "auto",
    sam_model: str | None = None,
    prompt_style: str = "samllm",
    seed: int = 0,
    skip_bad: bool = False,
) -> tuple[pa.Table, dict[str, Any], list[str]]:
    """LC-LLM scenes of `path` as a samples table with splits, SAM fits and texts (see converters/lcllm.py).

    Args:
        recording_id: id of the scenes' "recording" (default: the file's stem, made safe).
        split: train, val or test for every scene; auto: from the file name, else by scene (seeded hash).
        sam_model: SAM variant fitted to the lane changes' four truth points (default
            samllm.sam.DEFAULT_MODEL).
        prompt_style: wording of the prompts and JSONL messages.
        skip_bad: leave malformed scenes out (listed in the returned errors) instead of stopping.

    Returns:
        (table, stats, errors): one row per (well-formed) scene, in file order.
    """
    from samllm.converters.lcllm import read_scenes, scenes_table
    from samllm.samples.build import fit_sam_columns

    path = Path(path)
    rid = recording_id or re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem).lstrip(".-_") or "lcllm"
    scenes, errors = read_scenes(path, rid, skip_bad=skip_bad)
    table = scenes_table(scenes.rows)
    model = sam_model or sam.DEFAULT_MODEL
    table, failed = fit_sam_columns(table, model)
    which = _split_from_name(path) if split == "auto" else split
    if which is None:
        table, _ = assign_splits(table, seed, "agent")
    elif which in SPLITS:
        table = table.append_column("split", pa.array([which] * table.num_rows, pa.string()))
    else:
        raise SamllmError(f"split must be auto, train, val or test, got {split!r}")
    table = schema.conform("samples", add_texts(table, prompt_style, lenient=True), str(path))
    return table, _import_stats(path, table, scenes, errors, failed, model, prompt_style), errors


def _import_stats(
    path: Path,
    table: pa.Table,
    scenes: ImportedScenes,
    errors: list[str],
    failed: np.ndarray,
    model: str,
    prompt_style: str,
) -> dict[str, Any]:
    """The stats.json of an LC-LLM import: counts by intention and split, source defects, malformed
    scenes, SAM fit failures and mean RMSE (m), missing answers per format."""
    labels = table.column("intention").to_numpy()
    splits = np.asarray(table.column("split").to_pylist())
    names = INTENTION_NAMES
    stats: dict[str, Any] = {
        "source": {"format": "lcllm", "file": str(path), "scenes": len(scenes.rows) + len(errors)},
        "sam_model": model,
        "prompt_style": prompt_style,
        "recordings": 1,
        "samples": int(table.num_rows),
        "by_intention": {n: int((labels == i).sum()) for i, n in enumerate(names)},
        "by_split": {
            s: {n: int(((labels == i) & (splits == s)).sum()) for i, n in enumerate(names)} for s in SPLITS
        },
        "defects": {"ay_equals_minus_ax": int(scenes.defects["ay_equals_minus_ax"])},
        "dropped": {"malformed_scene": len(errors)} if errors else {},
        "sam_fit": {
            "failed": int(failed.sum()),
            "mean_rmse_m": float(
                np.nanmean(table.column("sam_rmse").to_numpy(zero_copy_only=False).astype(float))
            )
            if (labels > 0).any()
            else None,
        },
        "answers_missing": {f: int(table.column(f"answer_{f}").null_count) for f in format_names()},
    }
    return stats


def simulation_summary(path: Path) -> str | None:
    """One line on the simulator settings of the recordings at `path` (their XX_simulation.json), for the
    dataset stats and the adapter card; None when none of them is simulated."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    configs = []
    for f in sorted(folder.glob("*_simulation.json")):
        try:
            cfg = json.loads(f.read_text(encoding="utf-8")).get("config") or {}
        except (OSError, ValueError, AttributeError):
            continue
        if isinstance(cfg, dict):
            configs.append(cfg)
    if not configs:
        return None

    def span(key: str, default: float, fmt: str = "g") -> str:
        vals = [float(c.get(key, default)) for c in configs]
        return f"{min(vals):{fmt}}" if min(vals) == max(vals) else f"{min(vals):{fmt}}-{max(vals):{fmt}}"

    lanes = sorted({int(c.get("lanes", 3)) for c in configs})
    return (
        f"{len(configs)} simulated recordings (samllm simulate): {'/'.join(map(str, lanes))} lanes, "
        f"lane width {span('lane_width', 3.75)} m, flow {span('flow', 2400)} veh/h, "
        f"trucks {span('truck_share', 0.2)}, "
        f"position noise {span('position_noise', 0.0)} m, seeds {span('seed', 0)}"
    )
