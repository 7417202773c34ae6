"""`samllm convert INPUT... OUTDIR`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from samllm.cli.source_options import SourceOptionsCommand
from samllm.cli.types import INPUT
from samllm.engine import Task
from samllm.engine.options import engine_options


@click.command("convert", cls=SourceOptionsCommand)
@click.argument("sources", metavar="INPUT...", nargs=-1, required=True, type=INPUT)
@click.argument("outdir", type=click.Path(path_type=Path, file_okay=False))
@click.option(
    "--to",
    "to",
    type=click.Choice(["both", "parquet", "mcap"]),
    default="both",
    show_default=True,
    help="Output format(s): a Parquet folder OUTDIR/<id>/, an MCAP file OUTDIR/<id>.mcap, or both.",
)
@click.option("--no-scene", is_flag=True, help="MCAP without the /scene (foxglove.SceneUpdate) channel.")
@engine_options
def convert(
    sources: tuple[Path, ...],
    outdir: Path,
    to: str,
    no_scene: bool,
    engine_name: str = "local",
    address: str | None = None,
    workers: int | None = None,
    cpus_per_worker: float | None = None,
    **source_values: Any,
) -> None:
    """Convert a highD recording or dataset folder, a ROS 1/ROS 2 bag, or an input of any installed source
    into the unified schema.

    \b
    ROS bags: topics are found by type (derived_object_msgs/ObjectArray, autoware(_auto)_perception_msgs/
    TrackedObjects, nav_msgs/Odometry); topics that cannot be decoded are skipped with a warning.

    INPUT is recognised by content: a highD folder, a recording prefix (data/01) or file (01_tracks.csv), a
    ROS 1 .bag, a ROS 2 bag folder or .mcap. Several INPUTs are read as one recording where their source
    takes split inputs (a split ROS 2 bag drive_0.db3 drive_1.db3, consecutive ROS 1 bags, merged in
    log-time order). The options of each source apply to its inputs only (an option of another source is
    refused). Each recording is written as OUTDIR/<recording_id>/ (tracks, agents, lanes Parquet +
    recording.json) and/or OUTDIR/<recording_id>.mcap (open it in Foxglove).
    Outputs appear only when complete; on bad input nothing is written for that recording and the exit
    code is 2.
    """
    from samllm.cli.source_options import given
    from samllm.sources import source_options

    inputs = list(sources) if len(sources) > 1 else sources[0]
    options = source_options(inputs, source_values, given(source_values))
    tasks = _tasks(inputs, options, (outdir, to, not no_scene))
    _run(tasks, outdir, (engine_name, address, workers, cpus_per_worker))


def _tasks(inputs: Path | list[Path], options: dict[str, Any], output: tuple) -> list[Task]:
    """One task per recording the input's source plans (several inputs read as one are one task); each
    writes its outputs atomically. `output` is (outdir, to, with_scene)."""
    from samllm.engine.jobs import source_tasks
    from samllm.store.paths import input_paths

    found = source_tasks(inputs, **options)
    paths = [p for src in (inputs if isinstance(inputs, list) else [inputs]) for p in input_paths(src)]
    return [Task(t.name, (*t.args, *output, paths)) for t in found]


def _run(tasks: list[Task], outdir: Path, engine_args: tuple) -> None:
    """Convert on the engine, one log line per recording written, then the summary and the failures."""
    import logging

    from samllm.engine.jobs import convert_one
    from samllm.engine.options import make_engine, report_failures

    log = logging.getLogger("samllm.convert")
    done = 0

    def report(outcome) -> None:
        nonlocal done
        # One line per recording on every kind of stderr (a bar alone says nothing in a CI log).
        for r in outcome.value or []:
            done += 1
            log.info(
                f"{r['recording_id']}: {r['agents']} agents, {r['rows']} rows -> " + ", ".join(r["outputs"])
            )

    with make_engine(*engine_args) as engine:
        outcomes = engine.map(convert_one, tasks, desc="convert", unit="recording", on_result=report)
    click.echo(f"converted {done} recording(s) into {outdir}")
    report_failures(outcomes)
