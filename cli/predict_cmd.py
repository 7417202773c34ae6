"""`samllm predict DATASET --predictor NAME --split test --out P.parquet`."""

from __future__ import annotations

import json

import click

from samllm.cli.speed_options import speed_kwargs, speed_options
from samllm.cli.types import BATCH, SEED, THREADS, count
from samllm.predictors import names as predictor_names
from samllm.prompts.formats import format_names


@click.command("predict")
@click.argument("dataset", type=click.Path(exists=True))
@click.option(
    "--predictor",
    "-p",
    type=click.Choice(list(predictor_names())),
    default="llm",
    show_default=True,
    help="Who predicts: the fine-tuned LLM, constant velocity, constant acceleration or the MLP baseline.",
)
@click.option(
    "--split", default="test", show_default=True, help="Samples of this split ('all' for every row)."
)
@click.option("--out", "-o", type=click.Path(), required=True, help="Predictions Parquet to write.")
@click.option("--limit", type=count(1), default=None, help="Only the first N samples of the split.")
@click.option(
    "--adapter", default=None, help="llm: adapter folder (default: the shipped one); 'none' = bare base."
)
@click.option("--model", default=None, help="llm: base model id or folder (default: the adapter's).")
@click.option(
    "--format",
    "fmt",
    type=click.Choice(list(format_names())),
    default=None,
    help="llm: answer format (default: the adapter's).",
)
@click.option(
    "--dtype",
    default="auto",
    show_default=True,
    help="llm: torch dtype, auto | float32 | bfloat16 | float16 (auto: bfloat16 where supported).",
)
@click.option(
    "--device",
    default="auto",
    show_default=True,
    help="llm: torch device, auto (cuda when present, else cpu) | cpu | cuda | cuda:N | mps.",
)
@click.option(
    "--batch-size", type=BATCH, default=8, show_default=True, help="llm: prompts generated together."
)
@click.option(
    "--max-new-tokens",
    type=count(1, 8192),
    default=None,
    help="llm: generation budget per answer in tokens (default: set per answer format).",
)
@click.option(
    "--retries",
    type=count(0, 20),
    default=2,
    show_default=True,
    help="llm: sampled retries of unparsable answers.",
)
@click.option(
    "--constrain/--no-constrain",
    default=True,
    show_default=True,
    help="llm: force exactly the format's number of trajectory points while decoding.",
)
@click.option("--threads", type=THREADS, default=None, help="torch CPU threads.")
@click.option(
    "--prompt-style",
    type=click.Choice(["samllm", "lcllm"]),
    default=None,
    help="llm: wording of the scene (default: the adapter's; another is refused).",
)
@click.option(
    "--mlp-model",
    type=click.Path(exists=True),
    default=None,
    help="mlp: saved model (default: fit on train).",
)
@click.option("--save-mlp", type=click.Path(), default=None, help="mlp: save the fitted model here.")
@click.option(
    "--seed",
    type=SEED,
    default=0,
    show_default=True,
    help="Seed of sampled LLM retries and of the MLP's fit.",
)
@speed_options
def predict(
    dataset,
    predictor,
    split,
    out,
    limit,
    adapter,
    model,
    fmt,
    dtype,
    device,
    batch_size,
    max_new_tokens,
    retries,
    constrain,
    threads,
    prompt_style,
    mlp_model,
    save_mlp,
    seed,
    **speed,
):
    """Predict intention and 4 s trajectory for every sample of a `samllm dataset` folder."""
    from samllm.cli.progress import counting_bar
    from samllm.predictors.run import run_predict

    opts: dict = {}
    if predictor == "llm":
        opts = dict(
            adapter=adapter,
            model=model,
            format=fmt,
            dtype=dtype,
            device=device,
            batch_size=batch_size,
            max_new_tokens=max_new_tokens,
            retries=retries,
            threads=threads,
            seed=seed,
            constrain=constrain,
            prompt_style=prompt_style,
            **speed_kwargs(speed),
        )
    elif predictor == "mlp":
        opts = dict(seed=seed)
        if mlp_model:
            opts["model_path"] = mlp_model
    with counting_bar(f"predict ({predictor})", unit="prediction") as progress:
        summary = run_predict(
            dataset, predictor, out, split=split, limit=limit, save_mlp=save_mlp, on_progress=progress, **opts
        )
    click.echo(json.dumps(summary, indent=2))
