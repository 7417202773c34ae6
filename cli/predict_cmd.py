"""`samllm predict DATASET --predictor NAME --split test --out P.parquet`."""

from __future__ import annotations

import json

import click

from samllm.cli.llm_options import llm_kwargs, llm_options, refuse_llm_only
from samllm.cli.types import count
from samllm.predictors import names as predictor_names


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
@click.option(
    "--limit",
    type=count(0),
    default=None,
    help="Predict only N samples of the split, evenly spaced (as replay's and demo's --limit); 0: all.",
)
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="Print the summary as JSON on stdout (counts, accuracy, timings) instead of text.",
)
@click.option(
    "--mlp-model",
    type=click.Path(exists=True),
    default=None,
    help="mlp: saved model (default: fit on train).",
)
@click.option("--save-mlp", type=click.Path(), default=None, help="mlp: save the fitted model here.")
@llm_options
def predict(dataset, predictor, split, out, limit, as_json, mlp_model, save_mlp, **values):
    """Predict intention and 4 s trajectory for every sample of a `samllm dataset` folder."""
    from samllm.cli.progress import counting_bar
    from samllm.predictors.run import run_predict

    refuse_llm_only(predictor)
    limit = limit or None  # 0 means all, as in replay and demo
    llm = llm_kwargs(values)
    opts: dict = {}
    if predictor == "llm":
        opts = llm
    elif predictor == "mlp":
        opts = dict(seed=llm["seed"])
        if mlp_model:
            opts["model_path"] = mlp_model
    with counting_bar(f"predict ({predictor})", unit="prediction") as progress:
        summary = run_predict(
            dataset, predictor, out, split=split, limit=limit, save_mlp=save_mlp, on_progress=progress, **opts
        )
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    acc = summary.get("intention_acc")
    click.echo(
        f"{summary.get('samples', 0)} predictions ({predictor}) -> {out}"
        + (f", intention accuracy {acc:.1%}" if isinstance(acc, float) else "")
        + (f", {summary['wall_s']:.1f} s" if "wall_s" in summary else "")
    )
