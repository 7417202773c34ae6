"""`samllm convert INPUT... OUTDIR`."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

from samllm.cli.types import INPUT, between
from samllm.engine.options import engine_options

if TYPE_CHECKING:
    from samllm.engine import Task


@click.command("convert")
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
@click.option(
    "--recordings", default=None, help="highD dataset folders: recordings to convert, e.g. 1-10,12."
)
@click.option("--no-scene", is_flag=True, help="MCAP without the /scene (foxglove.SceneUpdate) channel.")
@click.option(
    "--topic",
    multiple=True,
    help="ROS bags: topic(s) to convert, names or glob patterns such as '/perception/*' (repeatable; "
    "default: every supported type).",
)
@click.option(
    "--exclude-topic",
    multiple=True,
    help="ROS bags: topic(s) never read, names or glob patterns (repeatable), e.g. a second tracker "
    "or a /tf you do not trust.",
)
@click.option(
    "--lanes",
    "lanes_file",
    type=click.Path(path_type=Path, dir_okay=False),
    default=None,
    help="ROS bags: road description (JSON/YAML) instead of lanes inferred from the tracks.",
)
@click.option(
    "--time-source",
    type=click.Choice(["header", "log"]),
    default="header",
    show_default=True,
    help="ROS bags: take time from message header stamps or from the bag's log time.",
)
@click.option(
    "--rate",
    type=between(0, 1000, min_open=True),
    default=25.0,
    show_default=True,
    help="ROS bags: resampling rate (Hz).",
)
@click.option(
    "--max-gap",
    type=between(0, 3600, min_open=True),
    default=0.5,
    show_default=True,
    help="ROS bags: a track with no state for longer than this (s) is split into two agents.",
)
@click.option(
    "--fixed-frame",
    multiple=True,
    help="ROS bags: frame id(s) taken as fixed (default map, world, "
    "odom, earth, utm); objects in other frames are moved with the ego odometry or /tf.",
)
@click.option(
    "--tf-tolerance",
    type=between(0, 60),
    default=0.2,
    show_default=True,
    help="ROS bags: how far (s) a stamp may lie outside the transforms and still be moved.",
)
@click.option(
    "--recording-id", default=None, help="ROS bags: id of the (first) recording (default: bag name)."
)
@engine_options
def convert(
    sources: tuple[Path, ...],
    outdir: Path,
    to: str,
    recordings: str | None,
    no_scene: bool,
    topic: tuple[str, ...],
    exclude_topic: tuple[str, ...],
    lanes_file: Path | None,
    time_source: str,
    rate: float,
    max_gap: float,
    fixed_frame: tuple[str, ...],
    tf_tolerance: float,
    recording_id: str | None,
    engine_name: str = "local",
    address: str | None = None,
    workers: int | None = None,
    cpus_per_worker: float | None = None,
) -> None:
    """Convert a highD recording or dataset folder, or a ROS 1/ROS 2 bag, into the unified schema.

    \b
    ROS bags: topics are found by type (derived_object_msgs/ObjectArray, autoware(_auto)_perception_msgs/
    TrackedObjects, nav_msgs/Odometry); topics that cannot be decoded are skipped with a warning.

    INPUT is recognised by content: a highD folder, a recording prefix (data/01) or file (01_tracks.csv), a
    ROS 1 .bag, a ROS 2 bag folder or .mcap. Several INPUTs are ROS bags read as one recording (a split
    ROS 2 bag drive_0.db3 drive_1.db3, consecutive ROS 1 bags), merged in log-time order. Each recording
    is written as OUTDIR/<recording_id>/ (tracks, agents, lanes Parquet + recording.json) and/or
    OUTDIR/<recording_id>.mcap (open it in Foxglove).
    Outputs appear only when complete; on bad input nothing is written for that recording and the exit
    code is 2.
    """
    from samllm.converters.detect import parse_recording_list

    wanted = parse_recording_list(recordings)
    kind = _source_kind(sources)
    options: dict = {}
    if kind == "rosbag":
        options = {
            "topic": list(topic) or None,
            "lanes": lanes_file,
            "time_source": time_source,
            "rate": rate,
            "max_gap": max_gap,
            "tf_tolerance": tf_tolerance,
            "recording_id": recording_id,
            "exclude_topics": list(exclude_topic),
        }
        if fixed_frame:
            options["fixed_frames"] = tuple(fixed_frame)
    tasks = _tasks(sources, wanted, options, (outdir, to, not no_scene))
    _run(tasks, outdir, (engine_name, address, workers, cpus_per_worker))


def _source_kind(sources: tuple[Path, ...]) -> str:
    """The kind of the first INPUT; several INPUTs must all be ROS bags (one split recording)."""
    from samllm.errors import SourceError
    from samllm.sources import detect

    input_path = sources[0]
    kind = detect(input_path)
    for other in sources[1:]:
        if kind != "rosbag" or detect(other) != "rosbag":
            raise SourceError(
                "several INPUTs are read as one recording only when all are ROS bags (split "
                "bags); convert other sources one at a time",
                other if kind == "rosbag" else input_path,
            )
    return kind


def _tasks(sources: tuple[Path, ...], wanted: set[int] | None, options: dict, output: tuple) -> list[Task]:
    """One task per recording (a bag is one task: it may hold several); each writes its outputs
    atomically. Several bags are one task too: one source read as one recording. `output` is (outdir,
    to, with_scene)."""
    from samllm.engine import Task
    from samllm.engine.jobs import source_tasks
    from samllm.store.paths import input_paths

    input_path = sources[0]
    inputs = [p for src in sources for p in input_paths(src)]
    found = (
        source_tasks(input_path, wanted, **options)
        if len(sources) == 1
        else [Task(input_path.name, ("rosbag", list(sources), options))]
    )
    return [Task(t.name, (*t.args, *output, inputs)) for t in found]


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
