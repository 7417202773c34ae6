"""Where the per-recording work of convert, dataset, replay and evaluate runs: `LocalEngine` (default,
in this process, no Ray needed) or `RayEngine` (`pip install -e '.[ray]'`): one interface, `Engine.map`.

    with get_engine("ray", workers=2) as engine:
        outcomes = engine.map(convert_one, tasks, desc="convert")
"""

from __future__ import annotations

from samllm.engine.base import Engine, Outcome, Setup, Task, error_text
from samllm.engine.local import LocalEngine
from samllm.errors import SamllmError

ENGINES = ("local", "ray")


def get_engine(
    name: str = "local",
    workers: int | None = None,
    address: str | None = None,
    cpus_per_worker: float | None = None,
    gpus_per_worker: float = 0.0,
    num_cpus: int | None = None,
) -> Engine:
    """An engine by name.

    Args:
        name: "local" or "ray".
        workers: concurrent tasks or actors (Ray); the local engine runs one at a time.
        address: Ray only: "auto", "HOST:PORT", or None for $RAY_ADDRESS, else a private local Ray.
        cpus_per_worker, gpus_per_worker: resources each Ray task or actor reserves (see RayEngine).
        num_cpus: CPUs of a private local Ray (default: all of the machine's).

    Raises:
        SamllmError: unknown engine, options that need Ray given to the local engine, Ray not installed.
    """
    if name == "local":
        if workers not in (None, 1):
            raise SamllmError(
                f"--workers {workers} needs --engine ray; the local engine runs one recording at a time"
            )
        if address:
            raise SamllmError("--address needs --engine ray")
        return LocalEngine()
    if name == "ray":
        from samllm.engine.ray_engine import RayEngine

        return RayEngine(
            workers=workers,
            address=address,
            cpus_per_worker=cpus_per_worker,
            gpus_per_worker=gpus_per_worker,
            num_cpus=num_cpus,
        )
    raise SamllmError(f"unknown engine {name!r}; choose one of {', '.join(ENGINES)}")


__all__ = ["ENGINES", "Engine", "LocalEngine", "Outcome", "Setup", "Task", "error_text", "get_engine"]
