"""`samllm schema`: print the unified schema."""

from __future__ import annotations

import json

import click


@click.command("schema")
@click.option(
    "--markdown", is_flag=True, help="Print the human page (schemas/README.md) instead of the JSON."
)
def schema_cmd(markdown: bool) -> None:
    """Print the unified schema (fields, types, units, frames) that every converter writes."""
    from samllm import schema

    click.echo(schema.markdown() if markdown else json.dumps(schema.load(), indent=2))
