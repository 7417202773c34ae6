"""The per-recording work of each command, as module-level functions an engine can ship to a worker
(Ray pickles them by reference, so they live in an importable module, never in `__main__`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from samllm.engine.base import Task
from samllm.recording import Recording
from samllm.source_api import SourceTask

if TYPE_CHECKING:
    import pyarrow as pa

    from samllm.evaluate.metrics import EvalSet
    from samllm.predictors.base import Predictor
    from samllm.replay.run import ReplayResult
    from samllm.samples.config import SampleConfig

# --- sources: one task per recording ------------------------------------------------------------------


def source_tasks(
    path: Path | Sequence[Path], recordings: set[int] | None = None, **options: Any
) -> list[Task]:
    """One engine task per unit of work the input's source plans (samllm.sources.plan: a recording where
    the source can tell them apart, else the input), in a fixed order. Each task's args are
    (SourceTask,), for `load_source` in whichever process runs it.

    Raises:
        SourceError: nothing readable at `path`.
    """
    from samllm.sources import plan

    return [Task(t.name, (t,)) for t in plan(path, recordings, **options)]


def load_source(task: SourceTask) -> list[Recording]:
    """The recording(s) of one task made by `source_tasks`, read by the source that planned it."""
    from samllm.sources import load_task

    return list(load_task(task))


# --- convert --------------------------------------------------------------------------------------------


def convert_one(
    task: SourceTask, outdir: Path, to: str, scene: bool, inputs: list[Path]
) -> list[dict[str, Any]]:
    """Convert one source into OUTDIR/<id>/ and/or OUTDIR/<id>.mcap (each written atomically).

    Returns:
        per recording: recording_id, agents, rows, outputs (paths as text, folders ending in '/').
    """
    from samllm.store.outputs import save_recording
    from samllm.store.paths import child, refuse_overlap

    done = []
    for rec in load_source(task):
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


def sample_one(task: SourceTask, cfg: SampleConfig) -> list[tuple[pa.Table, dict[str, Any]]]:
    """The samples of one source (samllm.samples.build.build_recording_samples): [(table, stats)] per
    recording. Keep-lane sampling is seeded by (seed, recording id), so it does not depend on which worker
    or in which order a recording is sampled."""
    from samllm.samples.build import build_recording_samples

    return [build_recording_samples(rec, cfg) for rec in load_source(task)]


# --- replay ---------------------------------------------------------------------------------------------


def make_predictor(name: str, opts: dict[str, Any]) -> Predictor:
    """The predictor, built once per worker (an LLM loads its weights here)."""
    from samllm.predictors import get_predictor

    return get_predictor(name, **opts)


def replay_one(
    predictor: Predictor,
    log: Path | SourceTask,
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


def replay_inputs(logs: list[Path]) -> list[tuple[Path, Path | SourceTask]]:
    """What a replay of `logs` covers, as (the LOG given, what to replay): a folder whose source plans
    several recordings (a folder of converted recordings, by the one folder rule of
    samllm.converters.converted_source; a highD dataset folder; a plug-in's folder) stands for each of
    them, in its source's order, as do the recordings of a folder that holds just one; any other input (a
    file, a prefix, a bag folder) is replayed as it is.

    Raises:
        SourceError: an input no source reads.
    """
    from samllm.sources import plan

    out: list[tuple[Path, Path | SourceTask]] = []
    for log in map(Path, logs):
        if not log.is_dir():  # a file or a prefix is one input, read (and checked) when it is replayed
            out.append((log, log))
            continue
        tasks = plan(log)
        one = len(tasks) == 1 and not (isinstance(tasks[0].input, Path) and tasks[0].input != log)
        out.extend([(log, log)] if one or not tasks else [(log, t) for t in tasks])
    return out


def replay_name(log: Path | SourceTask) -> str:
    """The output name of a replayed input: its recording name (01.mcap -> 01, a Parquet folder's name, a
    task's name)."""
    if isinstance(log, SourceTask):
        return log.name
    log = Path(log)
    return log.name.removesuffix(".mcap") if log.is_file() else log.name


def replay_label(log: Path | SourceTask) -> str:
    """How a replayed input is named in summaries: its path, or a task's own path or name."""
    if isinstance(log, SourceTask):
        return str(log.input) if isinstance(log.input, Path) else log.name
    return str(log)


# --- evaluate -------------------------------------------------------------------------------------------


def load_eval_one(path: Path, against: Path | None) -> EvalSet:
    """One replay MCAP or prediction Parquet as an EvalSet (samllm.evaluate.load.load_any)."""
    from samllm.evaluate.load import load_any

    return load_any(path, against)
