"""`samllm stats PATH`."""

from __future__ import annotations

import json
from pathlib import Path

import click

from samllm.cli.types import INPUT, between


@click.command("stats")
@click.argument("path", type=INPUT)
@click.option(
    "--recordings", default=None, help="highD dataset folders: recordings to include, e.g. 1-10,12."
)
@click.option(
    "--threshold",
    type=between(0, 10, min_open=True),
    default=0.05,
    show_default=True,
    help="Lateral speed (m/s) above which a vehicle counts as moving across (lane-change duration).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the statistics as JSON.")
def stats(path: Path, recordings: str | None, threshold: float, as_json: bool) -> None:
    """Lane-change statistics of a raw highD(-format) recording or dataset folder, or a converted recording
    (Parquet folder, .mcap, or a folder of them): counts by direction, duration, lateral displacement,
    peak lateral speed, lane changes per vehicle, visibility time. Definitions: `samllm.stats`."""
    from samllm.converters.detect import parse_recording_list
    from samllm.stats import format_stats, iter_any, lane_change_stats

    s = lane_change_stats(iter_any(path, parse_recording_list(recordings)), threshold=threshold)
    click.echo(json.dumps(s, indent=2) if as_json else format_stats(s))
