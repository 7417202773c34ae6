"""The engine interface: run one function over a list of tasks (one per recording), locally or on Ray.

A command lists its work as `Task`s and hands them to `Engine.map` with a module-level function; it never
knows which engine runs them. `Setup` names state that is built once per worker (a predictor holding a
model) and passed to the function as its first argument.
"""

from __future__ import annotations

import abc
import logging
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from samllm.errors import SamllmError

log = logging.getLogger("samllm.engine")


@dataclass(frozen=True)
class Task:
    """One unit of work: `fn(*args)` (or `fn(state, *args)` with a Setup); `name` (a recording id, a file
    name) is how a failure is reported."""

    name: str
    args: tuple = ()


@dataclass(frozen=True)
class Setup:
    """State built once per worker: `fn(*args, **kwargs)` (fn at module level, picklable arguments: Ray
    sends it to every actor; no functools.partial, no lambda)."""

    fn: Callable[..., Any]
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)

    def build(self) -> Any:
        return self.fn(*self.args, **self.kwargs)


@dataclass
class Outcome:
    """What one task gave: its value, or the error that stopped it (`error` text names the input)."""

    name: str
    value: Any = None
    error: str | None = None
    #: The exception itself where the engine can keep it (the local engine), to be raised as it was.
    exception: BaseException | None = None
    #: Peak resident memory of the process that ran the task, up to its end (MB; a worker's whole life).
    peak_rss_mb: float | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def error_text(exc: BaseException) -> str:
    """A one-line reason: a samllm error's own message (it names the file), an OS error's path and cause,
    else the exception's type and message."""
    if isinstance(exc, SamllmError):
        return str(exc)
    if isinstance(exc, OSError):
        reason = (exc.strerror or str(exc)).lower()
        return f"{reason}: {exc.filename}" if exc.filename is not None else reason
    return f"{type(exc).__name__}: {exc}"


def peak_rss_mb() -> float | None:
    """This process's peak resident set size so far (MB), where the OS reports it."""
    try:
        import resource
    except ImportError:  # not on Windows
        return None
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def call_task(
    fn: Callable[..., Any], task: Task, state: Any = None, stateful: bool = False, keep_exception: bool = True
) -> Outcome:
    """Run one task and catch its failure into the Outcome (the other tasks go on)."""
    try:
        value = fn(state, *task.args) if stateful else fn(*task.args)
    except Exception as exc:  # any failure of one recording is that recording's, reported by name
        log.debug("task %s failed:\n%s", task.name, traceback.format_exc())
        return Outcome(
            task.name,
            error=error_text(exc),
            exception=exc if keep_exception else None,
            peak_rss_mb=peak_rss_mb(),
        )
    return Outcome(task.name, value=value, peak_rss_mb=peak_rss_mb())


class Engine(abc.ABC):
    """Runs tasks; `LocalEngine` in this process, `RayEngine` on a Ray cluster. Use as a context manager."""

    #: "local" or "ray"
    name: str = "engine"

    def __init__(self, workers: int | None = None):
        self.workers = workers

    @abc.abstractmethod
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
        """Run `fn` over `tasks`; returns one Outcome per task, in the order of `tasks`.

        Args:
            fn: a module-level function: fn(*task.args), or fn(state, *task.args) when `setup` is given.
            tasks: the work, one task per recording.
            setup: state built once per worker (LocalEngine: once; RayEngine: once per actor).
            desc, unit: progress bar label and unit (a bar is shown for more than one task).
            on_result: called in the driver with each Outcome as it arrives (completion order).

        With a single task, its failure is raised (one input that fails is bad input, exit code 2); with
        several, failures come back as Outcomes with `error` set and the other tasks finish.
        """

    def describe(self) -> dict[str, Any]:
        """Engine name, workers and (Ray) address and start-up time, for summaries and benchmarks."""
        return {"engine": self.name, "workers": self.workers}

    def close(self) -> None:
        """Release what the engine started (Ray: the private local cluster)."""
        return None

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def raise_single(outcomes: list[Outcome]) -> None:
    """With one task, raise its failure as the error it was (locally) or as a SamllmError (Ray)."""
    if len(outcomes) == 1 and not outcomes[0].ok:
        exc = outcomes[0].exception
        if exc is not None:
            raise exc
        raise SamllmError(outcomes[0].error or "failed")
