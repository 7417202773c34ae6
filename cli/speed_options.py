"""The LLM decoding speed options shared by `samllm predict` and `samllm replay`, made from their one
declaration, samllm.models.speedups.Speedups (name, default, help)."""

from __future__ import annotations

from collections.abc import Callable

import click

from samllm.models.speedups import Speedups

#: The speed options' keyword names (Speedups' fields), plus quantize (approximate, so not a Speedup).
SPEED_NAMES = Speedups.names()
SPEED_KEYS = (*SPEED_NAMES, "quantize")


def speed_options(fn: Callable) -> Callable:
    """Add --<option>/--no-<option> for every field of Speedups (exact, on by default) and --quantize
    (opt-in)."""
    options = [
        click.option(
            f"--{name.replace('_', '-')}/--no-{name.replace('_', '-')}",
            name,
            default=True,
            show_default=True,
            help="llm: " + Speedups.help(name),
        )
        for name in SPEED_NAMES
    ]
    options.append(
        click.option(
            "--quantize",
            type=click.Choice(["none", "int8"]),
            default="none",
            show_default=True,
            help="llm: int8 dynamic quantisation of the Linear layers but the output head, per output "
            "channel (CPU, float32; approximate, accuracy in bench/RESULTS.md).",
        )
    )
    for opt in reversed(options):
        fn = opt(fn)
    return fn


def speed_kwargs(values: dict) -> dict:
    """LLMPredictor keyword arguments from a command's option values (pops them from `values`)."""
    out = {key: values.pop(key) for key in SPEED_KEYS if key in values}
    if out.get("quantize") == "none":
        out["quantize"] = None
    return out
