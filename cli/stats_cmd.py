"""`samllm stats PATH`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from samllm.cli.source_options import SourceOptionsCommand
from samllm.cli.types import INPUT, between


@click.command("stats", cls=SourceOptionsCommand)
@click.argument("path", type=INPUT)
@click.option(
    "--threshold",
    type=between(0, 10, min_open=True),
    default=0.05,
    show_default=True,
    help="Lateral speed (m/s) above which a vehicle counts as moving across (lane-change duration).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the statistics as JSON.")
def stats(path: Path, threshold: float, as_json: bool, **source_values: Any) -> None:
    """Lane-change statistics of a raw highD(-format) recording or dataset folder, or a converted recording
    (Parquet folder, .mcap, or a folder of them): counts by direction, duration, lateral displacement,
    peak lateral speed, lane changes per vehicle, visibility time. Definitions: `samllm.stats`. The input's
    source options (as for samllm convert) choose what is read."""
    from samllm.cli.source_options import given
    from samllm.sources import source_options
    from samllm.stats import format_stats, iter_any, lane_change_stats

    options = source_options(path, source_values, given(source_values))
    s = lane_change_stats(iter_any(path, **options), threshold=threshold)
    click.echo(json.dumps(s, indent=2) if as_json else format_stats(s))
