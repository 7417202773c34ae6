"""The per-recording work of each command, as module-level functions an engine can ship to a worker
(Ray pickles them by reference, so they live in an importable module, never in `__main__`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from samllm.engine.base import Task
from samllm.recording import Recording

if TYPE_CHECKING:
    import pyarrow as pa

    from samllm.evaluate.metrics import EvalSet
    from samllm.predictors.base import Predictor
    from samllm.replay.run import ReplayResult
    from samllm.samples.config import SampleConfig

# --- sources: one task per recording ------------------------------------------------------------------


def source_tasks(
    path: Path, recordings: set[int] | None = None, folders: bool = False, **options: Any
) -> list[Task]:
    """One task per recording at `path`, in a fixed order: each highD recording of a dataset folder, each
    converted recording of a folder of them (`folders`: Parquet subfolders or .mcap files, as `samllm
    convert` writes them), else the input as one task (a bag may hold several recordings).

    Each task's args are (kind, source, options) for `load_source`.

    Raises:
        SourceError: nothing readable at `path`.
    """
    from samllm.sources import detect
    from samllm.store.parquet import looks_like_parquet_recording

    path = Path(path)
    if folders and path.is_dir() and not looks_like_parquet_recording(path):
        subs = sorted(p for p in path.iterdir() if looks_like_parquet_recording(p))
        if not subs:
            subs = sorted(p for p in path.iterdir() if p.suffix == ".mcap" and p.is_file())
        if subs:
            return [Task(p.name, ("converted", p, {})) for p in subs]
    kind = detect(path)
    if kind == "highD":
        from samllm.converters.highd import find_recordings

        return [Task(f.recording_id, ("highD", f, {})) for f in find_recordings(path, recordings)]
    return [Task(path.name, (kind, path, options))]


def load_source(kind: str, source: Any, options: dict[str, Any]) -> list[Recording]:
    """The recording(s) of one task made by `source_tasks`."""
    if kind == "highD":
        from samllm.converters.highd import read_recording

        return [read_recording(source)]
    if kind == "converted":
        from samllm.store import load_recording

        return [load_recording(source)]
    from samllm.sources import open_recordings as iter_recordings

    return list(iter_recordings(source, None, **options))


# --- convert --------------------------------------------------------------------------------------------


def convert_one(
    kind: str, source: Any, options: dict[str, Any], outdir: Path, to: str, scene: bool, inputs: list[Path]
) -> list[dict[str, Any]]:
    """Convert one source into OUTDIR/<id>/ and/or OUTDIR/<id>.mcap (each written atomically).

    Returns:
        per recording: recording_id, agents, rows, outputs (paths as text, folders ending in '/').
    """
    from samllm.store.outputs import save_recording
    from samllm.store.paths import child, refuse_overlap

    done = []
    for rec in load_source(kind, source, options):
        folder, mcap = child(outdir, rec.recording_id), child(outdir, f"{rec.recording_id}.mcap")
        for p in (folder, mcap):
            refuse_overlap(p, inputs)
        written = save_recording(
            rec,
            folder if to in ("both", "parquet") else None,
            mcap if to in ("both", "mcap") else None,
            scene=scene,
        )
        done.append(
            {
                "recording_id": rec.recording_id,
                "agents": rec.agents.num_rows,
                "rows": rec.tracks.num_rows,
                "outputs": [f"{p}/" if p == folder else str(p) for p in written],
            }
        )
    return done


# --- dataset --------------------------------------------------------------------------------------------


def sample_one(
    kind: str, source: Any, options: dict[str, Any], cfg: SampleConfig
) -> list[tuple[pa.Table, dict[str, Any]]]:
    """The samples of one source (samllm.samples.build.build_recording_samples): [(table, stats)] per
    recording. Keep-lane sampling is seeded by (seed, recording id), so it does not depend on which worker
    or in which order a recording is sampled."""
    from samllm.samples.build import build_recording_samples

    return [build_recording_samples(rec, cfg) for rec in load_source(kind, source, options)]


# --- replay ---------------------------------------------------------------------------------------------


def make_predictor(name: str, opts: dict[str, Any]) -> Predictor:
    """The predictor, built once per worker (an LLM loads its weights here)."""
    from samllm.predictors import get_predictor

    return get_predictor(name, **opts)


def replay_one(
    predictor: Predictor,
    log: Path,
    out: Path,
    mode: str,
    every: float,
    batch_size: int,
    limit: int | None,
    predictions_only: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> ReplayResult:
    """One recording through `predictor` into the MCAP `out` (samllm.replay.replay: written atomically)."""
    from samllm.replay import replay

    return replay(
        log,
        out,
        predictor,
        mode=mode,
        every=every,
        batch_size=batch_size,
        limit=limit,
        progress=progress,
        predictions_only=predictions_only,
    )


def replay_inputs(logs: list[Path]) -> list[Path]:
    """The recordings a replay of `logs` covers: a folder that is no recording itself stands for its
    converted recordings (.mcap files, else Parquet recording folders), in name order."""
    from samllm.store.parquet import looks_like_parquet_recording

    out: list[Path] = []
    for log in map(Path, logs):
        if log.is_dir() and not looks_like_parquet_recording(log):
            mcaps = sorted(p for p in log.iterdir() if p.suffix == ".mcap" and p.is_file())
            subs = mcaps or sorted(p for p in log.iterdir() if looks_like_parquet_recording(p))
            out.extend(subs or [log])  # a highD folder or a bag folder: replay reports what it is
        else:
            out.append(log)
    return out


def replay_name(log: Path) -> str:
    """The output name of a replayed input: its recording name (01.mcap -> 01, a Parquet folder's name)."""
    log = Path(log)
    return log.name.removesuffix(".mcap") if log.is_file() else log.name


# --- evaluate -------------------------------------------------------------------------------------------


def load_eval_one(path: Path, against: Path | None) -> EvalSet:
    """One replay MCAP or prediction Parquet as an EvalSet (samllm.evaluate.load.load_any)."""
    from samllm.evaluate.load import load_any

    return load_any(path, against)
