"""`samllm evaluate PREDICTIONS...`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from samllm.engine.options import engine_options
from samllm.evaluate.gates import GATES

if TYPE_CHECKING:
    from samllm.evaluate import EvalSet


@click.command("evaluate")
@click.argument("predictions", nargs=-1, required=True, type=click.Path(path_type=Path, dir_okay=False))
@click.option(
    "--against",
    type=click.Path(path_type=Path),
    default=None,
    help="Dataset folder (samples.parquet) holding the ground truth of prediction Parquets.",
)
@click.option(
    "--out",
    "outdir",
    type=click.Path(path_type=Path, file_okay=False),
    default=None,
    help="Write report.md, report.json and the plots here.",
)
@click.option(
    "--fail-under",
    "fail_under",
    default=None,
    help="Quality gates, e.g. acc=0.97,lat4=0.40 (exit code 1 if any predictor misses one). Gates: "
    + "; ".join(f"{name}: {text}" for name, (text, _, _) in GATES.items())
    + ".",
)
@click.option(
    "--by",
    "by",
    multiple=True,
    type=click.Choice(["vy", "lane", "road", "offset", "class"]),
    help="Also break the results down by the scene at its time (needs --against): vy = |vy| band (m/s), "
    "lane = lane position, road = number of lanes, offset = time to the crossing (s), class = vehicle class. "
    "Repeat for several tables.",
)
@click.option("--plots/--no-plots", default=True, show_default=True, help="Write the PNG plots (with --out).")
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="Print the results as JSON on stdout (one object per predictor, as report.json) instead of tables.",
)
@engine_options
def evaluate_cmd(
    predictions: tuple[Path, ...],
    against: Path | None,
    outdir: Path | None,
    fail_under: str | None,
    by: tuple[str, ...],
    plots: bool,
    as_json: bool = False,
    engine_name: str = "local",
    address: str | None = None,
    workers: int | None = None,
    cpus_per_worker: float | None = None,
) -> None:
    """Evaluate replay MCAPs and/or prediction Parquets the way the paper does: Table 1 (accuracy and RMSE
    per class, time per sample), Table 2 (RMSE at 1-4 s), confusion matrices, output sizes; several
    predictors side by side. Files of the same predictor (e.g. one replay per recording) are pooled."""
    from samllm.evaluate import evaluate, markdown_report, parse_gates

    gates = parse_gates(fail_under)
    if by and against is None:
        raise click.UsageError("--by needs --against DATASET (the samples whose scenes are grouped)")
    sets = _load_sets(predictions, against, (engine_name, address, workers, cpus_per_worker))
    results = [evaluate(s) for s in sets]
    md = markdown_report(results, inputs=[str(p) for p in predictions])
    from samllm.evaluate.report import same_samples

    if not same_samples(results):
        counts = "; ".join(
            f"{r['predictor']}: " + "/".join(str(r["classes"][c]["n"]) for c in ("keep", "left", "right"))
            for r in results
        )
        click.echo(
            f"warning: the predictors were scored on different samples (keep/left/right: {counts})", err=True
        )
    if by and against is not None:
        md += "\n" + _breakdowns(sets, results, against, by)
    click.echo(json.dumps(results, indent=2) if as_json else md)
    if outdir is not None:
        _write_report(outdir, md, results, sets, plots=plots)
    _check_gates(results, gates)


def _breakdowns(
    sets: list[EvalSet], results: list[dict[str, Any]], against: Path, by: tuple[str, ...]
) -> str:
    """The --by tables (Markdown), also stored in each result under "by"."""

    from samllm.evaluate import breakdown as bd
    from samllm.predictors.run import read_samples

    cols = sorted({"sample_id", *(c for b in by for c in bd.COLUMNS[b])})
    samples = read_samples(against, columns=cols)
    parts = []
    for b in by:
        per = {s.name: bd.breakdown(s, bd.aligned_labels(s, samples, b)) for s in sets}
        for s, r in zip(sets, results, strict=True):
            r.setdefault("by", {})[b] = per[s.name]
        parts.append(f"\n## By {b}\n\n" + bd.markdown(b, per) + "\n")
    return "".join(parts)


def _load_sets(predictions: tuple[Path, ...], against: Path | None, engine_args: tuple) -> list[EvalSet]:
    """The files read on the engine (one task per file: on Ray, on the workers), then pooled here: files
    of the same predictor (one replay per recording, say) become one set. A file given twice or one that
    cannot be read is an error (a report over part of the files would mislead)."""
    from samllm.engine import Task
    from samllm.engine.jobs import load_eval_one
    from samllm.engine.options import make_engine
    from samllm.errors import SamllmError
    from samllm.evaluate.metrics import pool

    seen: dict[Path, Path] = {}
    for p in predictions:
        if p.resolve() in seen:
            raise SamllmError(f"{p} is given twice (as {seen[p.resolve()]}); each file is evaluated once")
        seen[p.resolve()] = p
    with make_engine(*engine_args) as engine:
        loaded = engine.map(
            load_eval_one, [Task(str(p), (p, against)) for p in predictions], desc="evaluate", unit="file"
        )
    bad = [o for o in loaded if not o.ok]
    if bad:  # bad input, exit code 2
        raise SamllmError("; ".join(o.error or o.name for o in bad))
    return pool([o.value for o in loaded])


def _write_report(
    outdir: Path, md: str, results: list[dict[str, Any]], sets: list[EvalSet], plots: bool
) -> None:
    """report.md, report.json and (with matplotlib) the plots in outdir, each file written atomically."""
    from samllm.store.atomic import atomic_file

    outdir.mkdir(parents=True, exist_ok=True)
    with atomic_file(outdir / "report.md") as tmp:
        tmp.write_text(md, encoding="utf-8")
    with atomic_file(outdir / "report.json") as tmp:
        tmp.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    if plots:
        from samllm.evaluate.plots import write_plots

        written = write_plots(sets, results, outdir)
        if not written:
            from samllm.extras import install_hint

            click.echo(f"plots skipped: matplotlib is not installed ({install_hint('plot')})", err=True)
    click.echo(f"report written to {outdir}", err=True)


def _check_gates(results: list[dict[str, Any]], gates: dict[str, float]) -> None:
    """Print each missed gate and exit 1 if any; else say how many passed."""
    from samllm.evaluate import check_gates

    failed = [msg for r in results for msg in check_gates(r, gates)]
    for msg in failed:
        click.echo(f"GATE FAILED: {msg}", err=True)
    if failed:
        raise SystemExit(1)
    if gates:
        click.echo(f"all {len(gates)} gate(s) passed for {len(results)} predictor(s)", err=True)
