"""The default engine: every task in this process, one after another (no Ray needed)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from samllm.engine.base import Engine, Outcome, Setup, Task, call_task, peak_rss_mb, raise_single


class LocalEngine(Engine):
    """Runs tasks in this process in order; `setup` is built once. `workers` is accepted and must be 1."""

    name = "local"

    def __init__(self, workers: int | None = None):
        super().__init__(1 if workers is None else workers)

    def map(
        self,
        fn: Callable[..., Any],
        tasks: Sequence[Task],
        *,
        setup: Setup | None = None,
        desc: str = "",
        unit: str = "recording",
        on_result: Callable[[Outcome], None] | None = None,
    ) -> list[Outcome]:
        from samllm.progress import progress_bar

        tasks = list(tasks)
        if not tasks:
            return []
        state = setup.build() if setup is not None else None
        if len(tasks) == 1:  # its error is the command's error, raised as it was (exit code 2)
            task = tasks[0]
            value = fn(state, *task.args) if setup is not None else fn(*task.args)
            out = Outcome(task.name, value=value, peak_rss_mb=peak_rss_mb())
            if on_result is not None:
                on_result(out)
            return [out]
        outcomes: list[Outcome] = []
        bar = progress_bar(desc or "tasks", total=len(tasks), unit=unit)
        try:
            for task in tasks:
                out = call_task(fn, task, state, stateful=setup is not None)
                outcomes.append(out)
                if on_result is not None:
                    on_result(out)
                bar.update(1)
        finally:
            bar.close()
        raise_single(outcomes)
        return outcomes
