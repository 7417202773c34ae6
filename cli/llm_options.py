"""The LLM predictor's options, shared by `samllm predict` and `samllm replay` so the two commands take the
same options with the same defaults (samllm.predictors.llm.LLMPredictor's arguments)."""

from __future__ import annotations

from collections.abc import Callable

import click

from samllm.cli.speed_options import SPEED_KEYS, speed_kwargs, speed_options
from samllm.cli.types import BATCH, SEED, THREADS, count
from samllm.prompts.formats import format_names

#: Option keyword -> LLMPredictor argument (the speed options are mapped by speed_kwargs).
LLM_KEYS = {
    "adapter": "adapter",
    "model": "model",
    "fmt": "format",
    "dtype": "dtype",
    "device": "device",
    "batch_size": "batch_size",
    "max_new_tokens": "max_new_tokens",
    "retries": "retries",
    "constrain": "constrain",
    "threads": "threads",
    "prompt_style": "prompt_style",
    "seed": "seed",
    "keep_bias": "keep_bias",
}


#: The options, in the order `--help` lists them.
LLM_OPTIONS = (
    click.option(
        "--adapter",
        default=None,
        help="llm: adapter folder (default: the shipped one); 'none' = bare base.",
    ),
    click.option("--model", default=None, help="llm: base model id or folder (default: the adapter's)."),
    click.option(
        "--format",
        "fmt",
        type=click.Choice(list(format_names())),
        default=None,
        help="llm: answer format (default: the adapter's).",
    ),
    click.option(
        "--dtype",
        default="auto",
        show_default=True,
        help="llm: torch dtype, auto | float32 | bfloat16 | float16 (auto: bfloat16 where supported).",
    ),
    click.option(
        "--device",
        default="auto",
        show_default=True,
        help="llm: torch device, auto (cuda when present, else cpu) | cpu | cuda | cuda:N | mps.",
    ),
    click.option(
        "--batch-size",
        type=BATCH,
        default=8,
        show_default=True,
        help="Samples per predictor call (llm: prompts generated together).",
    ),
    click.option(
        "--max-new-tokens",
        type=count(1, 8192),
        default=None,
        help="llm: generation budget per answer in tokens (default: set per answer format).",
    ),
    click.option(
        "--retries",
        type=count(0, 20),
        default=2,
        show_default=True,
        help="llm: sampled retries of unparsable answers.",
    ),
    click.option(
        "--constrain/--no-constrain",
        default=True,
        show_default=True,
        help="llm: force exactly the format's number of trajectory points while decoding.",
    ),
    click.option(
        "--keep-bias",
        type=click.FloatRange(-20, 20),
        default=0.0,
        show_default=True,
        help="llm: logits added to keeping the lane where the answer's thought decides (its 'Potential "
        "behavior' line): positive predicts fewer lane changes (a prior shift from the training mix toward "
        "the traffic's); 0 = the adapter's own answers.",
    ),
    click.option("--threads", type=THREADS, default=None, help="torch CPU threads."),
    click.option(
        "--prompt-style",
        type=click.Choice(["samllm", "lcllm"]),
        default=None,
        help="llm: wording of the scene (default: the adapter's; another is refused).",
    ),
    click.option(
        "--seed",
        type=SEED,
        default=0,
        show_default=True,
        help="Seed of sampled LLM retries (and of the MLP's fit in predict).",
    ),
)


def llm_options(fn: Callable) -> Callable:
    """Add the LLM predictor's options (and the decoding speed options) to a command."""
    fn = speed_options(fn)
    for opt in reversed(LLM_OPTIONS):
        fn = opt(fn)
    return fn


def llm_kwargs(values: dict) -> dict:
    """LLMPredictor keyword arguments from a command's option values (pops them from `values`)."""
    out = {arg: values.pop(key) for key, arg in LLM_KEYS.items() if key in values}
    out.update(speed_kwargs(values))
    return out


#: Options that only the LLM predictor reads (batch size, threads and seed also serve the baselines).
LLM_ONLY = (
    "adapter",
    "model",
    "fmt",
    "dtype",
    "device",
    "max_new_tokens",
    "retries",
    "constrain",
    "prompt_style",
    "keep_bias",
)


def refuse_llm_only(predictor: str) -> None:
    """Refuse (usage error, exit 2) LLM options given on the command line with another predictor, instead of
    ignoring them (`-p cv --adapter /nonexistent` used to exit 0)."""
    if predictor == "llm":
        return
    from click.core import ParameterSource

    ctx = click.get_current_context()
    given = [
        p.opts[0]
        for p in ctx.command.params
        if p.name in (*LLM_ONLY, *SPEED_KEYS)
        and ctx.get_parameter_source(p.name) is ParameterSource.COMMANDLINE
    ]
    if given:
        what = "LLM options" if len(given) > 1 else "an LLM option"
        raise click.UsageError(f"{', '.join(given)}: {what}, not read by --predictor {predictor}")
