"""The LLM decoding speed options shared by `samllm predict` and `samllm replay`, made from their one
declaration, samllm.models.speedups.Speedups (name, default, help)."""

from __future__ import annotations

from collections.abc import Callable

import click

from samllm.models.speedups import Speedups

#: The speed options' keyword names (Speedups' fields), plus quantize (approximate, so not a Speedup) and
#: the decoder backend with its GGUF weight type.
SPEED_NAMES = Speedups.names()
SPEED_KEYS = (*SPEED_NAMES, "quantize", "backend", "gguf_type")


def speed_options(fn: Callable) -> Callable:
    """Add --<option>/--no-<option> for every field of Speedups (exact, on by default), --quantize (opt-in)
    and --backend / --gguf-type."""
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
    options.append(
        click.option(
            "--backend",
            type=click.Choice(["torch", "llamacpp"]),
            default="torch",
            show_default=True,
            help="llm: decoder backend: samllm's torch decoder, or llama.cpp's CPU kernels on a GGUF export "
            "of the merged model (same grammar, probes and retries; needs `pip install 'samllm[llamacpp]'`; "
            "speed and agreement per CPU kind in bench/RESULTS.md).",
        )
    )
    options.append(
        click.option(
            "--gguf-type",
            type=click.Choice(["f32", "q8_0"]),
            default="f32",
            show_default=True,
            help="llm, --backend llamacpp: weights of the GGUF export, f32 (the same weights) or q8_0 "
            "(8-bit blocks of 32: approximate).",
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
