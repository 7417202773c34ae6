"""`samllm dataset INPUT OUTDIR`: prediction samples, SAM fits and training texts."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from samllm import sam
from samllm.cli.source_options import SourceOptionsCommand
from samllm.cli.types import INPUT, SEED, between, count
from samllm.engine.options import engine_options

if TYPE_CHECKING:
    import pyarrow as pa

    from samllm.engine import Outcome
    from samllm.samples.config import SampleConfig


def _mix(text: str) -> tuple[int, int, int]:
    try:
        parts = tuple(int(v) for v in text.split(":"))
    except ValueError:
        parts = ()
    if len(parts) != 3:
        raise click.BadParameter(f"expected keep:left:right, e.g. 1836:428:502, got {text!r}")
    return parts


def _offsets(text: str, horizon: float) -> tuple[float, ...]:
    from samllm.errors import SamllmError
    from samllm.samples.config import parse_offsets

    try:
        return parse_offsets(text, horizon)
    except SamllmError as exc:
        raise click.BadParameter(str(exc), param_hint="--lc-offsets") from None


@click.command("dataset", cls=SourceOptionsCommand)
@click.argument("input_path", metavar="INPUT", type=INPUT)
@click.argument("outdir", type=click.Path(path_type=Path, file_okay=False))
@click.option(
    "--seed", type=SEED, default=0, show_default=True, help="Seed of keep-lane sampling and the split."
)
@click.option(
    "--split-by",
    type=click.Choice(["auto", "recording", "agent"]),
    default="auto",
    show_default=True,
    help="auto: by recording with >= 3 recordings, else by vehicle.",
)
@click.option("--mix", default="1836:428:502", show_default=True, help="keep:left:right proportions.")
@click.option(
    "--num-keep", type=count(0, 10**7), default=None, help="Exact number of keep samples per recording."
)
@click.option(
    "--history", type=between(0, 60, min_open=True), default=2.0, show_default=True, help="T_input (s)."
)
@click.option(
    "--gap",
    type=between(0, 60),
    default=0.0,
    show_default=True,
    help="t_h between last observation and prediction (s).",
)
@click.option(
    "--horizon",
    type=between(0.4, 60),
    default=4.0,
    show_default=True,
    help="T_p (s): the prediction horizon (at least 0.4 s, four answer points 0.1 s apart).",
)
@click.option(
    "--lc-offsets",
    default="0",
    show_default=True,
    help="Seconds before the boundary crossing at which each lane change is sampled: a list (0,0.5,1), a "
    "range start:stop:step (0:4:0.25, stop excluded) or horizon[:step] = every step s (0.2) whose crossing "
    "lies within the horizon (0 = at the crossing, the paper's protocol; real scenes are taken earlier).",
)
@click.option(
    "--sam-model",
    type=click.Choice(list(sam.MODELS)),
    default=sam.DEFAULT_MODEL,
    show_default=True,
    help="SAM variant fitted to the lane changes (samllm.sam).",
)
@click.option(
    "--prompt-style",
    type=click.Choice(["samllm", "lcllm"]),
    default="samllm",
    show_default=True,
    help="Wording of the prompts: samllm's, or LC-LLM's released data's (like-for-like comparisons).",
)
@click.option(
    "--fit-report", is_flag=True, help="Fit every SAM variant and compare their errors (stats.json)."
)
@click.option(
    "--tokenizer",
    type=click.Path(path_type=Path, exists=True),
    default=None,
    help="tokenizer.json or a Hugging Face tokenizer folder, for token counts of the answers.",
)
@engine_options
def dataset(
    input_path: Path,
    outdir: Path,
    seed: int,
    split_by: str,
    mix: str,
    num_keep: int | None,
    history: float,
    gap: float,
    horizon: float,
    lc_offsets: str,
    sam_model: str | None,
    prompt_style: str,
    fit_report: bool,
    tokenizer: Path | None,
    engine_name: str = "local",
    address: str | None = None,
    workers: int | None = None,
    cpus_per_worker: float | None = None,
    **source_values: Any,
) -> None:
    """Build prediction samples from INPUT (highD, ROS bag, converted recordings, any installed source) into
    OUTDIR; the input's source options (as for samllm convert) choose what is read.

    Writes OUTDIR/samples.parquet (one row per sample), OUTDIR/jsonl/<format>/<split>.jsonl (chat
    messages for training) and OUTDIR/stats.json (counts, drop reasons, output sizes, fit report).
    """
    from samllm.dataset import write_dataset
    from samllm.engine.options import report_failures
    from samllm.samples.config import SampleConfig

    cfg = SampleConfig(
        history_s=history,
        gap_s=gap,
        horizon_s=horizon,
        mix=_mix(mix),
        num_keep=num_keep,
        seed=seed,
        sam_model=sam_model or sam.DEFAULT_MODEL,
        lc_offsets=_offsets(lc_offsets, horizon),
    )
    tok = _load_tokenizer(tokenizer) if tokenizer is not None else None  # refused before the work, not after
    engine_args = (engine_name, address, workers, cpus_per_worker)
    options = _source_options(input_path, source_values)
    table, stats, outcomes = _sample_recordings(
        input_path, options, cfg, (split_by, prompt_style), engine_args
    )
    _add_reports(table, stats, input_path, fit_report, tok)
    write_dataset(table, stats, outdir)
    _print_summary(stats, outdir, fit_report)
    report_failures(outcomes)


def _source_options(input_path: Path, values: dict[str, Any]) -> dict[str, Any]:
    """The input's source options from the command line (samllm.sources.source_options)."""
    from samllm.cli.source_options import given
    from samllm.errors import SourceError
    from samllm.sources import source_options

    try:
        return source_options(input_path, values, given(values))
    except SourceError as exc:
        if not exc.reason.startswith("not a recognised source"):
            raise
        raise SourceError(
            f"{exc.reason}; samllm dataset also reads a folder of converted recordings", exc.path
        ) from None


def _sample_recordings(
    input_path: Path, options: dict[str, Any], cfg: SampleConfig, texts: tuple[str, str], engine_args: tuple
) -> tuple[pa.Table, dict[str, Any], list[Outcome]]:
    """(table, stats, outcomes): the samples of every recording of INPUT (read with the source's
    `options`), one engine task per recording; the split and texts (`texts`: split_by, prompt_style) are
    made here, from the results in input order."""
    from samllm.dataset import combine_samples
    from samllm.engine import Task
    from samllm.engine.jobs import sample_one, source_tasks
    from samllm.engine.options import make_engine

    tasks = [Task(t.name, (*t.args, cfg)) for t in source_tasks(input_path, **options)]
    with make_engine(*engine_args) as engine:
        outcomes = engine.map(sample_one, tasks, desc="dataset", unit="recording")
    split_by, prompt_style = texts
    table, stats = combine_samples(
        [s for o in outcomes if o.ok for s in o.value], cfg, split_by=split_by, prompt_style=prompt_style
    )
    if not all(o.ok for o in outcomes):
        stats["failed_recordings"] = {o.name: o.error for o in outcomes if not o.ok}
    return table, stats, outcomes


def _add_reports(
    table: pa.Table, stats: dict[str, Any], input_path: Path, fit_report: bool, tokenizer: Any
) -> None:
    """The optional parts of stats.json: simulator settings, the SAM fit report, token counts."""
    from samllm.dataset import fit_report as make_fit_report
    from samllm.dataset import simulation_summary
    from samllm.prompts import size_report
    from samllm.prompts.formats import format_names

    sim = simulation_summary(input_path)
    if sim:
        stats["simulation"] = sim
    if fit_report:
        stats["fit_report"] = make_fit_report(table)
    if tokenizer is not None:
        labels = table.column("intention").to_pylist()
        answers = {f: table.column(f"answer_{f}").to_pylist() for f in format_names()}
        stats["output_size"] = size_report(answers, labels, tokenizer)


def _print_summary(stats: dict[str, Any], outdir: Path, fit_report: bool) -> None:
    from samllm.prompts.formats import format_names

    by = stats["by_intention"]
    click.echo(
        f"{stats['samples']} samples (keep {by['keep']}, left {by['left']}, right {by['right']}) from "
        f"{stats['recordings']} recording(s), split by {stats['split_by']} -> {outdir}"
    )
    if any(stats["dropped"].values()):
        click.echo("dropped: " + ", ".join(f"{k} {v}" for k, v in stats["dropped"].items() if v))
    sizes = stats["output_size"]
    click.echo(
        "lane-change answer numbers: "
        + ", ".join(f"{f} {sizes[f]['numbers_lane_change'] or 0:.0f}" for f in format_names())
    )
    if fit_report:
        rep = stats["fit_report"]
        for m, r in rep["models"].items():
            click.echo(
                f"fit {m}: held-out mean RMSE {r['held_out_mean_rmse_m']:.4f} m, "
                f"median {r['held_out_median_rmse_m']:.4f} m"
            )
        click.echo(f"best SAM model: {rep['best']}")


def _load_tokenizer(path: Path):
    """A tokenizer from tokenizer.json or a Hugging Face tokenizer folder; anything else is a SourceError."""
    from samllm.errors import SourceError
    from samllm.extras import require

    require("llm", "--tokenizer")
    try:
        if path.is_file():
            from tokenizers import Tokenizer

            return Tokenizer.from_file(str(path))
        from transformers import AutoTokenizer

        return AutoTokenizer.from_pretrained(str(path), trust_remote_code=False, local_files_only=True)
    except Exception as exc:  # tokenizers and transformers raise many types for a file that is not one
        reason = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise SourceError(
            f"--tokenizer: not a tokenizer.json or a tokenizer folder ({reason})", path
        ) from None
