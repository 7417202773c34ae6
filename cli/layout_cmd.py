"""`samllm layout [--out FILE]`: the Foxglove layout for samllm's MCAP files."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("layout")
@click.option(
    "--out",
    type=click.Path(path_type=Path, dir_okay=False),
    default=None,
    help="Write the layout to this file instead of stdout.",
)
def layout_cmd(out: Path | None) -> None:
    """Print a Foxglove layout (JSON) for converted and replayed MCAPs: a 3D panel on /scene and
    /samllm/prediction/scene in display frame `map`, a Plot of the running errors in /samllm/metrics, a Log
    panel on /samllm/reasoning (LLM replays) and a Raw Messages panel on /samllm/prediction.

    In Foxglove: Layouts > Import from file, then open the MCAP."""
    from samllm.layout import layout_text
    from samllm.store.atomic import atomic_file

    text = layout_text()
    if out is None:
        click.echo(text, nl=False)
        return
    with atomic_file(out) as tmp:
        tmp.write_text(text, encoding="utf-8")
    click.echo(f"layout written to {out}", err=True)
