"""The click options every fanning-out command shares (--engine, --address, --workers, --cpus-per-worker)
and the end-of-run report of failed recordings (exit code 1)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import click

from samllm.engine.base import Outcome


def engine_options(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Add --engine, --address, --workers and --cpus-per-worker; the command gets them as `engine_opts`."""
    opts = [
        click.option(
            "--engine",
            "engine_name",
            type=click.Choice(["local", "ray"]),
            default="local",
            show_default=True,
            help="Where the recordings are processed: in this process, or on Ray "
            "(pip install -e '.[ray]'), one task or actor per recording.",
        ),
        click.option(
            "--address",
            default=None,
            help="Ray cluster to join: auto, or HOST:PORT of the head "
            "(default: $RAY_ADDRESS, else a private local Ray started for this run).",
        ),
        click.option(
            "--workers",
            type=click.IntRange(1, 4096),
            default=None,
            help="Ray: recordings processed at once (tasks or actors; default: the cluster's CPUs).",
        ),
        click.option(
            "--cpus-per-worker",
            type=click.FloatRange(0.01, 1024),
            default=None,
            help="Ray: CPUs each task or actor reserves (default 1; actors 0.5 when they would take "
            "every CPU).",
        ),
    ]
    for opt in reversed(opts):
        fn = opt(fn)
    return fn


def make_engine(
    engine_name: str,
    address: str | None,
    workers: int | None,
    cpus_per_worker: float | None,
    gpus_per_worker: float = 0.0,
):
    """The engine the options ask for (see samllm.engine.get_engine)."""
    from samllm.engine import get_engine

    return get_engine(
        engine_name,
        workers=workers,
        address=address,
        cpus_per_worker=cpus_per_worker,
        gpus_per_worker=gpus_per_worker,
    )


def report_failures(outcomes: list[Outcome], what: str = "recording") -> None:
    """Print the failed tasks by name on stderr and exit with code 1 when any failed (the others finished)."""
    failed = [o for o in outcomes if not o.ok]
    if not failed:
        return
    click.echo(f"{len(failed)} of {len(outcomes)} {what}(s) failed:", err=True)
    for o in failed:
        click.echo(f"  {o.name}: {o.error}", err=True)
    raise SystemExit(1)
