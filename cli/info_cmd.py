"""`samllm info PATH`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from samllm.cli.source_options import SourceOptionsCommand
from samllm.cli.types import INPUT


@click.command("info", cls=SourceOptionsCommand)
@click.argument("path", type=INPUT)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option(
    "--check",
    is_flag=True,
    help=(
        "Also run the consistency validator; exit 1 if it finds errors "
        "(warnings: lane-assignment artefacts, exit 0)."
    ),
)
def info(path: Path, as_json: bool, check: bool, **source_values: Any) -> None:
    """Summarise a raw (highD, ROS bag) or converted (Parquet folder, .mcap) recording: agents by class,
    frames, duration, lanes, lane changes, and for MCAP files the channels and their message counts. The
    input's source options (as for samllm convert) choose what is read."""
    from samllm.cli.source_options import given
    from samllm.info import format_summary, mcap_channels, summarize
    from samllm.sources import check_input, source_options
    from samllm.sources import open_recordings as iter_recordings

    channels = mcap_channels(path) if path.is_file() and path.suffix == ".mcap" else None
    problems_total = 0
    out = []
    # A source's own check of its raw files sees what the converted recording cannot (highD: tracksMeta's
    # lane-change counts, which the converter recomputes); other inputs are checked recording by recording.
    raw = check_input(path) if check else None
    for rec in iter_recordings(path, **source_options(path, source_values, given(source_values))):
        s = summarize(rec)
        if channels is not None:
            s["channels"] = channels
        if check:
            from samllm.validate import inspect_recording

            if raw is not None:
                mine = f"{rec.recording_id}: "
                s["problems"] = [p for p in raw.errors if p.startswith(mine)]
                s["warnings"] = [p for p in raw.warnings if p.startswith(mine)]
            else:
                res = inspect_recording(rec)
                s["problems"], s["warnings"] = res.errors, res.warnings
            problems_total += len(s["problems"])
        out.append(s)
        if not as_json:
            click.echo(format_summary(s, channels))
            if check:
                status = "ok" if not s["problems"] else f"{len(s['problems'])} problem(s)"
                if s["warnings"]:
                    status += f", {len(s['warnings'])} warning(s)"
                click.echo("  check       " + status)
                for p in s["problems"][:50]:
                    click.echo(f"    - {p}")
                for p in s["warnings"][:50]:
                    click.echo(f"    - warning: {p}")
    if as_json:
        click.echo(json.dumps(out if len(out) != 1 else out[0], indent=2))
    if problems_total:
        raise SystemExit(1)
