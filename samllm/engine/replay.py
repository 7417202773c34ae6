"""`samllm replay` over one or many recordings on an engine: one OUTDIR/<id>.mcap per recording, the
predictor built once per worker (LocalEngine: once; RayEngine: once per Ray Data actor)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from samllm.engine.base import Engine, Outcome, Setup, Task
from samllm.engine.jobs import make_predictor, replay_inputs, replay_label, replay_name, replay_one
from samllm.errors import SamllmError
from samllm.source_api import SourceTask


@dataclass(frozen=True)
class ReplayPlan:
    """Which input goes to which output; `single` when OUT names one output file (the classic form). Each
    job's input is a path, or one recording's SourceTask where a LOG stands for several (samllm.sources)."""

    jobs: list[tuple[Path | SourceTask, Path]]
    single: bool


def plan_replays(logs: list[Path], out: Path) -> ReplayPlan:
    """Outputs for `samllm replay LOG... OUT`: one LOG of one recording and an OUT that is not a folder (no
    trailing '/') -> OUT itself; several inputs, a LOG of several recordings (a folder of converted
    recordings, a dataset folder) or an OUT folder -> OUT/<id>.mcap each.

    Raises:
        SamllmError: an output would land outside OUT or on an input, two inputs share a name, or several
            recordings are asked to go into one file.
    """
    from samllm.store.paths import child, input_paths, refuse_overlap

    logs = [Path(p) for p in logs]
    expanded = replay_inputs(logs)
    text = str(out)
    as_dir = (
        out.is_dir()
        or text.endswith(("/", os.sep))
        or len(expanded) > 1
        or any(item is not log for log, item in expanded)
    )
    if not as_dir:
        refuse_overlap(Path(out), input_paths(logs[0]))
        return ReplayPlan([(logs[0], Path(out))], single=True)
    if out.suffix == ".mcap" and not out.is_dir():
        raise SamllmError(
            f"{len(expanded)} recordings to replay: OUT must be a folder (one <id>.mcap each), not {out}"
        )
    jobs: list[tuple[Path | SourceTask, Path]] = []
    seen: dict[str, str] = {}
    for log, item in expanded:
        name = replay_name(item)
        if name in seen:
            raise SamllmError(
                f"{replay_label(item)} and {seen[name]} would both be written as {name}.mcap; replay them "
                "into different folders"
            )
        seen[name] = replay_label(item)
        dest = child(out, f"{name}.mcap")
        refuse_overlap(dest, input_paths(log))
        jobs.append((item, dest))
    return ReplayPlan(jobs, single=False)


def run_replays(
    engine: Engine,
    plan: ReplayPlan,
    predictor: str,
    opts: dict[str, Any],
    mode: str,
    every: float,
    batch_size: int,
    limit: int | None,
    progress=None,
    on_result=None,
    predictions_only: bool = False,
) -> list[Outcome]:
    """Replay every job of `plan` on `engine`; Outcome.value is each recording's samllm.replay.ReplayResult.

    Args:
        progress: per-prediction callback for a single recording on the local engine (it cannot travel).
        predictions_only: write only samllm's channels (samllm.replay.replay), not a copy of each input.
    """
    if plan.jobs and not plan.single:
        Path(plan.jobs[0][1]).parent.mkdir(parents=True, exist_ok=True)
    extra = (progress,) if progress is not None and engine.name == "local" and len(plan.jobs) == 1 else ()
    tasks = [
        Task(replay_name(log), (log, dest, mode, every, batch_size, limit, predictions_only, *extra))
        for log, dest in plan.jobs
    ]
    return engine.map(
        replay_one,
        tasks,
        setup=Setup(make_predictor, (predictor, dict(opts))),
        desc=f"replay ({predictor})",
        unit="recording",
        on_result=on_result,
    )


def pooled_evaluation(outcomes: list[Outcome]) -> dict[str, Any] | None:
    """The evaluation of all replayed recordings together (samllm.evaluate over the pooled EvalSets)."""
    from samllm.evaluate import evaluate
    from samllm.evaluate.metrics import pool

    sets = [o.value.evalset() for o in outcomes if o.ok]
    if not sets:
        return None
    pooled = pool(sets)
    if len(pooled) != 1:
        raise SamllmError("internal: one predictor's replays did not pool into one set")
    return evaluate(pooled[0])
