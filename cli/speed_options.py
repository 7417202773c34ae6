"""The LLM decoding speed options shared by `samllm predict` and `samllm replay` (samllm.models.generate)."""

from __future__ import annotations

from collections.abc import Callable

import click

#: Keyword names the options add to a command, and the LLMPredictor arguments they map to.
SPEED_KEYS = {
    "prefix_cache": "prefix_cache",
    "fast_forward": "fast_forward",
    "sort_by_length": "sort",
    "buffer_cache": "buffer_cache",
    "pack_weights": "packed",
    "packed_gqa": "packed_gqa",
    "drafts": "drafts",
    "drop_finished": "drop_finished",
    "quantize": "quantize",
}


def speed_options(fn: Callable) -> Callable:
    """Add --prefix-cache, --fast-forward, --sort-by-length, --buffer-cache, --pack-weights, --packed-gqa,
    --drafts, --drop-finished (exact, on by default) and --quantize (opt-in)."""
    options = [
        click.option(
            "--prefix-cache/--no-prefix-cache",
            default=True,
            show_default=True,
            help="llm: compute the system prompt's key/values once and start every batch from them "
            "(exact: same answers).",
        ),
        click.option(
            "--fast-forward/--no-fast-forward",
            default=True,
            show_default=True,
            help="llm: append the answer grammar's fixed text without sampling, one forward pass per "
            "run of it (exact; needs --constrain).",
        ),
        click.option(
            "--sort-by-length/--no-sort-by-length",
            default=True,
            show_default=True,
            help="llm: batch prompts of similar token length (less padding), results in input order (exact).",
        ),
        click.option(
            "--buffer-cache/--no-buffer-cache",
            default=True,
            show_default=True,
            help="llm: keep a batch's key/values in one buffer allocated for the whole answer instead of "
            "growing the cache at every token (exact).",
        ),
        click.option(
            "--pack-weights/--no-pack-weights",
            default=True,
            show_default=True,
            help="llm: on the CPU in bfloat16, reorder the Linear weights for oneDNN once, not at every "
            "call (exact: bit-identical outputs).",
        ),
        click.option(
            "--packed-gqa/--no-packed-gqa",
            default=True,
            show_default=True,
            help="llm: attention over several new tokens on the key/value heads as they are, instead of "
            "copying the cache to every query head (exact up to float rounding).",
        ),
        click.option(
            "--drafts/--no-drafts",
            default=True,
            show_default=True,
            help="llm: speculative decoding: draft the next tokens from the answers already written and "
            "keep those the model itself chooses, several tokens per pass (exact).",
        ),
        click.option(
            "--drop-finished/--no-drop-finished",
            default=True,
            show_default=True,
            help="llm: with --buffer-cache, take finished answers out of the batch instead of carrying "
            "them along as padding (exact).",
        ),
        click.option(
            "--quantize",
            type=click.Choice(["none", "int8"]),
            default="none",
            show_default=True,
            help="llm: int8 dynamic quantisation of the Linear layers but the output head, per output "
            "channel (CPU, float32; approximate, accuracy in bench/RESULTS.md).",
        ),
    ]
    for opt in reversed(options):
        fn = opt(fn)
    return fn


def speed_kwargs(values: dict) -> dict:
    """LLMPredictor keyword arguments from a command's option values (pops them from `values`)."""
    out = {arg: values.pop(key) for key, arg in SPEED_KEYS.items() if key in values}
    if out.get("quantize") == "none":
        out["quantize"] = None
    return out
