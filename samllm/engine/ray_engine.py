"""The Ray engine: one Ray task per recording (core tasks, retried when a worker dies), or, for work that
holds a model, Ray Data `map_batches` over the tasks with a stateful actor class that builds the model once
per actor (`ActorPoolStrategy`, fractional CPUs on small machines, one GPU per actor when asked).

Ray is optional (`pip install -e '.[ray]'`); this module imports it only when an engine is made.
"""

from __future__ import annotations

import logging
import os
import pickle
import time
from collections.abc import Callable, Sequence
from typing import Any

from samllm.engine.base import Engine, Outcome, Setup, Task, call_task, error_text, raise_single
from samllm.errors import SamllmError
from samllm.extras import install_hint

log = logging.getLogger("samllm.engine")

#: How often a task is rerun when the process or node running it dies (not when it raises: that is the
#: recording's own failure, reported by name).
TASK_RETRIES = 3
SETUP_FAILED = "could not start the worker: "
INSTALL_HINT = install_hint("ray")


def import_ray():
    """`ray`, or a SamllmError naming the extra to install."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError:
        raise SamllmError(f"--engine ray needs Ray, which is not installed: {INSTALL_HINT}") from None
    return ray


def resolve_address(address: str | None) -> str:
    """The cluster to use: `address`, else $RAY_ADDRESS, else "local" (a private Ray started for this run)."""
    if address:
        return address
    return os.environ.get("RAY_ADDRESS") or "local"


def _run_one(fn: Callable[..., Any], task: Task) -> Outcome:
    """A Ray task: one recording (module level, so Ray pickles it by reference)."""
    return call_task(fn, task, keep_exception=False)


class _TaskActor:
    """The Ray Data UDF: builds the Setup's state once per actor, then runs one task per row."""

    def __init__(self, fn: Callable[..., Any], setup: Setup):
        self.fn = fn
        self.setup_error: str | None = None
        try:
            self.state = setup.build()
        except Exception as exc:  # reported with every task (a bad adapter is the command's error)
            self.state, self.setup_error = None, error_text(exc)

    def __call__(self, batch: dict[str, Any]) -> dict[str, Any]:
        import numpy as np

        out = []
        for payload in batch["task"]:
            task = pickle.loads(payload)
            if self.setup_error is not None:
                out.append(pickle.dumps(Outcome(task.name, error=SETUP_FAILED + self.setup_error)))
                continue
            out.append(
                pickle.dumps(call_task(self.fn, task, self.state, stateful=True, keep_exception=False))
            )
        return {"index": batch["index"], "outcome": np.array(out, dtype=object)}


def _quiet_ray() -> None:
    """Ray Data's notes (execution started/finished, deprecations of its own settings) stay out of samllm's
    stderr unless samllm runs with -v."""
    import warnings

    warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"ray(\.|$)")
    if not logging.getLogger("samllm").isEnabledFor(logging.DEBUG):
        logging.getLogger("ray.data").setLevel(logging.ERROR)


class RayEngine(Engine):
    """Tasks on Ray. Joins `address` ("auto", "HOST:PORT", $RAY_ADDRESS) or starts a private local Ray
    (address "local", no dashboard, usage stats off, on loopback) that `close()` stops again. An already
    initialised Ray in this process (tests, notebooks) is used as it is and left running.

    Args:
        workers: concurrent tasks / actors (default: the cluster's CPUs for tasks; for actors the CPUs, at
            most the number of tasks).
        address: see above.
        cpus_per_worker: CPUs each task or actor reserves (default 1 for tasks; for actors at most 1 and at
            most half a CPU each when the actors would otherwise take every CPU: Ray Data's own work needs
            some, and two 1-CPU actors on 2 cores starve it).
        gpus_per_worker: GPUs per actor (1 for `--device cuda`); tasks never take GPUs.
        num_cpus: CPUs of the private local Ray (default: all).
    """

    name = "ray"

    def __init__(
        self,
        workers: int | None = None,
        address: str | None = None,
        cpus_per_worker: float | None = None,
        gpus_per_worker: float = 0.0,
        num_cpus: int | None = None,
    ):
        super().__init__(workers)
        self.ray = import_ray()
        self.address = resolve_address(address)
        self.cpus_per_worker = cpus_per_worker
        self.gpus_per_worker = gpus_per_worker
        self._owned = False
        t0 = time.perf_counter()
        if not self.ray.is_initialized():
            kwargs: dict[str, Any] = {
                "address": self.address,
                "include_dashboard": False,
                "log_to_driver": False,
                "logging_level": logging.ERROR,
            }
            if self.address == "local":
                kwargs["_node_ip_address"] = "127.0.0.1"  # loopback: nothing listens on the network
                if num_cpus is not None:
                    kwargs["num_cpus"] = num_cpus
            else:
                kwargs.pop("include_dashboard")  # a cluster's head has its own settings
            try:
                self.ray.init(**kwargs)
            except ConnectionError as exc:
                raise SamllmError(f"cannot join the Ray cluster at {self.address!r}: {exc}") from None
            self._owned = True
        self.startup_s = time.perf_counter() - t0

    def cluster_cpus(self) -> float:
        return float(self.ray.cluster_resources().get("CPU", 1.0))

    def describe(self) -> dict[str, Any]:
        return {
            "engine": self.name,
            "workers": self.workers,
            "address": self.address,
            "startup_s": round(self.startup_s, 3),
            "cluster_cpus": self.cluster_cpus(),
        }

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
        bar = progress_bar(
            desc or "tasks", total=len(tasks), unit=unit, disable=None if len(tasks) > 1 else True
        )
        results: dict[int, Outcome] = {}

        def arrived(i: int, out: Outcome) -> None:
            results[i] = out
            if on_result is not None:
                on_result(out)
            bar.update(1)

        try:
            if setup is None:
                self._map_tasks(fn, tasks, arrived)
            else:
                self._map_actors(fn, tasks, setup, arrived)
        finally:
            bar.close()
        outcomes = [results[i] for i in range(len(tasks))]
        if all((o.error or "").startswith(SETUP_FAILED) for o in outcomes):
            raise SamllmError(outcomes[0].error or SETUP_FAILED)  # the predictor itself is bad: exit code 2
        raise_single(outcomes)
        return outcomes

    def _map_tasks(
        self, fn: Callable[..., Any], tasks: list[Task], arrived: Callable[[int, Outcome], None]
    ) -> None:
        """Ray core tasks, at most `workers` in flight, each retried when its worker or node dies."""
        ray = self.ray
        cpus = 1.0 if self.cpus_per_worker is None else self.cpus_per_worker
        width = self.workers or max(1, int(self.cluster_cpus() // max(cpus, 1e-3)))
        remote = ray.remote(_run_one).options(num_cpus=cpus, max_retries=TASK_RETRIES, retry_exceptions=False)
        fn_ref = ray.put(fn)
        pending: dict[Any, int] = {}
        queue = list(enumerate(tasks))
        while queue or pending:
            while queue and len(pending) < width:
                i, task = queue.pop(0)
                pending[remote.remote(fn_ref, task)] = i
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                i = pending.pop(ref)
                try:
                    out = ray.get(ref)
                except ray.exceptions.RayError as exc:  # the worker died TASK_RETRIES + 1 times
                    out = Outcome(
                        tasks[i].name, error=f"lost on Ray after {TASK_RETRIES} retries: {type(exc).__name__}"
                    )
                arrived(i, out)

    def _actor_cpus(self, size: int) -> float:
        if self.cpus_per_worker is not None:
            return self.cpus_per_worker
        total = self.cluster_cpus()
        return min(1.0, total / size) if size < total else min(1.0, total / (2 * size))

    def _map_actors(
        self, fn: Callable[..., Any], tasks: list[Task], setup: Setup, arrived: Callable[[int, Outcome], None]
    ) -> None:
        """Ray Data: one row per task through a pool of actors that each build `setup` once."""
        import ray.data

        _quiet_ray()
        ctx = ray.data.DataContext.get_current()
        ctx.enable_progress_bars = False  # the driver's bar counts recordings
        ctx.print_on_execution_start = False
        size = self.workers or max(1, min(len(tasks), int(self.cluster_cpus())))
        size = min(size, len(tasks))
        # Trust boundary: these bytes are made here, by this run's driver, for its own actors (and the
        # outcomes by those actors for this driver); they never come from a file or any user input. Ray moves
        # every object between its processes with (cloud)pickle anyway, so a Ray cluster must be one you
        # trust (README "Scaling out"); input files still go through samllm's readers inside each task.
        rows = [{"index": i, "task": pickle.dumps(t)} for i, t in enumerate(tasks)]
        source = ray.data.from_items(rows, override_num_blocks=len(rows))
        ds = source.map_batches(
            _TaskActor,
            fn_constructor_args=(fn, setup),
            batch_size=1,
            batch_format="numpy",
            compute=ray.data.ActorPoolStrategy(size=size),
            num_cpus=self._actor_cpus(size),
            num_gpus=self.gpus_per_worker or None,
        )
        seen: set[int] = set()
        for row in ds.iter_rows():
            i = int(row["index"])
            if i in seen:
                continue
            seen.add(i)
            arrived(i, pickle.loads(row["outcome"]))
        for i in range(len(tasks)):
            if i not in seen:
                arrived(i, Outcome(tasks[i].name, error="no result came back from Ray"))

    def close(self) -> None:
        if self._owned and self.ray.is_initialized():
            self.ray.shutdown()
            self._owned = False
