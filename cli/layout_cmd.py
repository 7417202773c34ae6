"""`samllm layout [--out FILE]`: the Foxglove layout for samllm's MCAP files."""

from __future__ import annotations

from pathlib import Path

import click

from samllm.cli.types import INPUT


@click.command("layout")
@click.option(
    "--out",
    type=click.Path(path_type=Path, dir_okay=False),
    default=None,
    help="Write the layout to this file instead of stdout.",
)
@click.option(
    "--recording",
    type=INPUT,
    default=None,
    help="Aim the 3D camera at this recording's road (a converted recording, replay MCAP, or a raw one such "
    "as sample/01); without it the camera looks at the map origin. A replay also sets the plotted errors' "
    "times (its time grid: 1-4 s by default).",
)
def layout_cmd(out: Path | None, recording: Path | None) -> None:
    """Print a Foxglove layout (JSON) for converted and replayed MCAPs: a 3D panel on /scene and
    /samllm/prediction/scene in display frame `map`, a Plot of the running errors in /samllm/metrics, a Log
    panel on /samllm/reasoning (LLM replays) and a Raw Messages panel on /samllm/prediction.

    In Foxglove: Layouts > Import from file, then open the MCAP. With --recording the 3D camera frames that
    recording's road (highD roads lie far from the map origin, e.g. x 0-421 m, y -33 to -10 m)."""
    from samllm.layout import layout_text
    from samllm.store.atomic import atomic_file
    from samllm.timegrid import DEFAULT

    target, distance, grid = (0.0, 0.0), 250.0, DEFAULT
    if recording is not None:
        from samllm.layout import replay_grid, road_view
        from samllm.sources import load_recording

        tracks = load_recording(recording).to_arrow("tracks")
        target, distance = road_view(tracks.column("x").to_numpy(), tracks.column("y").to_numpy())
        grid = replay_grid(recording) or DEFAULT
    text = layout_text(target, distance, grid)
    if out is None:
        click.echo(text, nl=False)
        return
    with atomic_file(out) as tmp:
        tmp.write_text(text, encoding="utf-8")
    click.echo(f"layout written to {out}", err=True)
