"""`samllm replay LOG OUT.mcap --predictor ...`."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

from samllm.cli.llm_options import llm_kwargs, llm_options, refuse_llm_only
from samllm.cli.types import INPUT, between, count
from samllm.engine.options import engine_options
from samllm.predictors import names as predictor_names

if TYPE_CHECKING:
    from samllm.source_api import SourceTask


@click.command("replay")
@click.argument("logs", metavar="LOG...", nargs=-1, required=True, type=INPUT)
@click.argument("out", type=click.Path(path_type=Path))
@click.option(
    "--predictor",
    "-p",
    "predictor_name",
    type=click.Choice(list(predictor_names())),
    default="llm",
    show_default=True,
    help="Who predicts: the fine-tuned LLM or a baseline.",
)
@click.option(
    "--mlp-model",
    type=click.Path(path_type=Path, exists=True, dir_okay=False),
    default=None,
    help="mlp: the saved model file (samllm predict --predictor mlp --save-mlp FILE).",
)
@click.option(
    "--mode",
    type=click.Choice(["events", "stream"]),
    default="events",
    show_default=True,
    help="events: the dataset's lane-change and keep-lane samples; stream: every visible vehicle "
    "every --every seconds, from the past only.",
)
@click.option(
    "--every",
    type=between(0.01, 3600),
    default=0.4,
    show_default=True,
    help="Stream mode: seconds between predictions.",
)
@click.option(
    "--limit",
    type=count(0),
    default=None,
    help="Predict only N samples, evenly spaced in time (the same ones for every predictor); 0: all.",
)
@click.option(
    "--predictions-only",
    is_flag=True,
    help="Write only samllm's channels (/samllm/*, on the input's clock) and metadata, not a copy of the "
    "input: a small file to open beside the input in Foxglove (evaluate reads it the same).",
)
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="Print a JSON summary on stdout (counts, timings, predictor, the evaluation) instead of text.",
)
@engine_options
@llm_options
def replay_cmd(
    logs: tuple[Path, ...],
    out: Path,
    predictor_name: str,
    mlp_model: Path | None,
    mode: str,
    every: float,
    limit: int | None,
    predictions_only: bool = False,
    as_json: bool = False,
    engine_name: str = "local",
    address: str | None = None,
    workers: int | None = None,
    cpus_per_worker: float | None = None,
    **values,
) -> None:
    """Replay a recording through a predictor into OUT.mcap: every input channel plus the predictions
    (/samllm/prediction), their drawing (/samllm/prediction/scene), the chain of thought
    (/samllm/reasoning) and running errors (/samllm/metrics). Open it in Foxglove.

    Several LOGs, a folder of recordings (converted recordings, a highD dataset, any source's folder), or
    an OUT folder (existing, or written with a trailing /): one OUT/<id>.mcap per recording, the predictor
    loaded once per worker (--engine ray: per actor); a recording that fails is named at the end (exit
    code 1) and the others are still written."""
    from samllm.cli.progress import counting_bar
    from samllm.engine.options import make_engine, report_failures
    from samllm.engine.replay import plan_replays, run_replays

    refuse_llm_only(predictor_name)
    limit = limit or None  # 0 means all, as in predict and demo
    only = predictions_only
    llm = llm_kwargs(values)
    batch_size = llm["batch_size"]
    opts = _predictor_options(predictor_name, llm, mlp_model)
    plan = plan_replays(list(logs), out)
    gpus = 1.0 if predictor_name == "llm" and llm["device"].startswith("cuda") else 0.0  # one GPU per actor
    with make_engine(engine_name, address, workers, cpus_per_worker, gpus) as engine:
        if not plan.single:
            outcomes = run_replays(
                engine, plan, predictor_name, opts, mode, every, batch_size, limit, predictions_only=only
            )
            _report_many(outcomes, plan, as_json)
            report_failures(outcomes)
            return
        with counting_bar(f"replay ({predictor_name})", unit="prediction") as progress:
            outcomes = run_replays(
                engine,
                plan,
                predictor_name,
                opts,
                mode,
                every,
                batch_size,
                limit,
                progress,
                predictions_only=only,
            )
    _report_one(plan.jobs[0][0], out, predictor_name, outcomes[0].value, as_json)


def _predictor_options(predictor_name: str, llm: dict, mlp_model: Path | None) -> dict:
    """The predictor's keyword options from the command line (LLM: the options shared with `samllm predict`,
    cli/llm_options.py; mlp: its model file, which it needs)."""
    opts: dict = {}
    if predictor_name == "llm":
        opts = dict(llm)
    elif predictor_name == "mlp":
        if mlp_model is None:
            raise click.UsageError(
                "--predictor mlp needs --mlp-model FILE (samllm predict --predictor mlp --save-mlp FILE)"
            )
        opts["model_path"] = mlp_model
    return opts


def _report_one(log: Path | SourceTask, out: Path, predictor_name: str, result, as_json: bool) -> None:
    """The summary of one recording's replay (text, or a JSON document) and its evaluation."""
    from samllm.cli.progress import rate_text
    from samllm.engine.jobs import replay_label
    from samllm.evaluate import evaluate

    r = evaluate(result.evalset())
    if as_json:
        import json

        summary = {
            "log": replay_label(log),
            "out": str(out),
            "predictor": predictor_name,
            "mode": result.mode,
            "predictions": result.predictions,
            "stamps": result.stamps,
            "predict_s": result.predict_s,
            "total_s": result.total_s,
            "s_per_prediction": result.predict_s / result.predictions if result.predictions else None,
            "describe": result.describe,
            "queries": result.stats,
            "evaluation": r,
        }
        click.echo(json.dumps(summary, indent=2, default=str))
        return
    click.echo(
        f"{result.predictions} predictions at {result.stamps} stamps -> {out} "
        f"({rate_text(result.predictions, result.predict_s)}, total {result.total_s:.1f} s)"
    )
    if r["samples"]:
        acc = r["overall_accuracy"]
        lat = r["lc_lat_rmse_last"]
        click.echo(
            f"evaluated {r['samples']}: intention accuracy {acc:.4f}, lane-change lateral RMSE at 4 s "
            + ("n/a" if lat is None else f"{lat:.3f} m")
            + f", parse failures {r['parse_failures']}"
        )


def _report_many(outcomes, plan, as_json: bool) -> None:
    """Per-recording lines (or one JSON document) and the evaluation of all recordings pooled."""
    from samllm.engine.jobs import replay_label
    from samllm.engine.replay import pooled_evaluation

    r = pooled_evaluation(outcomes)
    if as_json:
        import json

        rows = [
            {
                "log": replay_label(log),
                "out": str(dest),
                "predictions": o.value.predictions,
                "stamps": o.value.stamps,
                "predict_s": o.value.predict_s,
                "total_s": o.value.total_s,
                "queries": o.value.stats,
            }
            if o.ok
            else {"log": replay_label(log), "out": None, "error": o.error}
            for (log, dest), o in zip(plan.jobs, outcomes, strict=True)
        ]
        click.echo(json.dumps({"recordings": rows, "evaluation": r}, indent=2, default=str))
        return
    for (_, dest), o in zip(plan.jobs, outcomes, strict=True):
        if o.ok:
            click.echo(f"{o.name}: {o.value.predictions} predictions at {o.value.stamps} stamps -> {dest}")
    done = sum(o.ok for o in outcomes)
    click.echo(f"replayed {done} of {len(outcomes)} recording(s) into {plan.jobs[0][1].parent}")
    if r and r["samples"]:
        lat = r["lc_lat_rmse_last"]
        click.echo(
            f"evaluated {r['samples']} (pooled): intention accuracy {r['overall_accuracy']:.4f}, lane-change "
            "lateral RMSE at 4 s "
            + ("n/a" if lat is None else f"{lat:.3f} m")
            + f", parse failures {r['parse_failures']}"
        )
