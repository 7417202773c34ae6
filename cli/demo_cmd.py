"""`samllm demo [OUTDIR] [--limit N]`: the main job on the embedded sample, as `make demo` runs it."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import click

from samllm.cli.types import THREADS, count

#: What the demo writes into OUTDIR; a rerun replaces exactly these, and refuses a folder holding others.
OWN = ("converted", "dataset", "replay", "eval", "demo.json")
PREDICTORS = ("llm", "cv", "ca")


def _run(args: list[str]) -> None:
    """One `samllm ...` step, in this process (the same parsing, messages and errors as on the shell)."""
    # The `samllm` group that dispatched to demo, taken from the context rather than imported (cli.main
    # imports the commands: importing it back would be a loop).
    root = click.get_current_context().find_root()
    # The nested run configures logging again: hand it the outer -v/-q (before or after `demo`).
    level = int(root.meta.get("samllm.verbosity", 0))
    flags = ["-v"] * level if level > 0 else ["-q"] * -level
    click.echo(click.style("$ samllm " + " ".join(args), bold=True), err=True)
    root.command.main(args=[*flags, *args], prog_name="samllm", standalone_mode=False)


@click.command(
    "demo",
    epilog="""\b
Examples:
  samllm demo                        # demo-out/, 100 samples per recording and predictor
  samllm demo /tmp/d --limit 2       # a quick look: 2 samples per recording and predictor
  samllm demo --predictor cv --predictor ca --limit 0   # only the baselines, every sample

\b
Time on 2 CPU cores (the LLM's 200 samples dominate; bench/RESULTS.md):
  native bf16 (AVX-512 BF16 / AMX): about 2-3.5 minutes (0.45-0.85 s per LLM sample, bfloat16)
  AVX2 only (e.g. AMD EPYC):        about 6 minutes (1.6 s per LLM sample, float32)
  `samllm demo --limit 20` predicts a fifth of that.
""",
)
@click.argument(
    "outdir", type=click.Path(path_type=Path, file_okay=False), default="demo-out", required=False
)
@click.option(
    "--limit",
    type=count(0),
    default=100,  # 40 before the decoder was 2.5x faster (issue 15, bench/RESULTS.md): the same time
    show_default=True,
    help="Samples predicted per recording and predictor, evenly spaced in time (the same ones for every "
    "predictor); 0 predicts them all (the LLM takes seconds per sample on a CPU).",
)
@click.option(
    "--predictor",
    "-p",
    "predictors",
    type=click.Choice(PREDICTORS),
    multiple=True,
    help="Predictor(s) to replay (repeatable; default: llm, cv and ca).",
)
@click.option(
    "--source",
    type=click.Path(path_type=Path, exists=True),
    default=None,
    help="highD folder to run on instead of the embedded sample (any `samllm convert` input).",
)
@click.option("--plots/--no-plots", default=True, show_default=True, help="Write the PNG plots of evaluate.")
@click.option("--adapter", default=None, help="llm: adapter folder (default: the shipped one).")
@click.option(
    "--device", default="auto", show_default=True, help="llm: torch device (auto | cpu | cuda | cuda:N)."
)
@click.option(
    "--dtype", default="auto", show_default=True, help="llm: torch dtype (auto | float32 | bfloat16)."
)
@click.option("--threads", type=THREADS, default=None, help="llm: torch CPU threads.")
def demo(
    outdir: Path,
    limit: int,
    predictors: tuple[str, ...],
    source: Path | None,
    plots: bool,
    adapter: str | None = None,
    device: str = "auto",
    dtype: str = "auto",
    threads: int | None = None,
) -> None:
    """Run the main job on the embedded sample (two simulated 6-minute highD-format recordings):
    convert (Parquet + MCAP, checked) -> dataset -> replay of every recording through the shipped LLM
    adapter and the constant-velocity / constant-acceleration baselines -> evaluate (the paper's tables).

    Leaves OUTDIR/converted/, OUTDIR/dataset/, OUTDIR/replay/<id>_<predictor>.mcap (open them in Foxglove
    with `samllm layout`), OUTDIR/eval/ (report.md, report.json, plots) and OUTDIR/demo.json (what ran,
    how long). A rerun replaces these; an OUTDIR holding other files is refused (exit 2).
    """
    from samllm.embedded_sample import sample_dir

    src = Path(source) if source is not None else sample_dir()
    chosen = tuple(dict.fromkeys(predictors)) or PREDICTORS
    if "llm" in chosen:
        _require_llm_extra()
    _clear(outdir)
    started = time.perf_counter()
    steps: list[dict] = []
    llm_args = [
        *(["--adapter", adapter] if adapter else []),
        *(["--device", device] if device != "auto" else []),
        *(["--dtype", dtype] if dtype != "auto" else []),
        *(["--threads", str(threads)] if threads else []),
    ]
    if llm_args and "llm" not in chosen:
        raise click.UsageError(f"{llm_args[0]}: an LLM option, but the llm predictor is not chosen")
    replays = _pipeline(src, outdir, chosen, limit, plots, steps, llm_args)
    summary = {
        "source": str(src),
        "limit": limit or None,
        "predictors": list(chosen),
        "steps": steps,
        "wall_s": round(time.perf_counter() - started, 3),
        "replays": replays,
        "report": str(outdir / "eval" / "report.json"),
    }
    (outdir / "demo.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    click.echo(
        f"done in {summary['wall_s']:.0f} s: annotated MCAPs in {outdir / 'replay'}/ (open them in Foxglove; "
        f"`samllm layout > samllm.json` for the panels), report and plots in {outdir / 'eval'}/",
        err=True,
    )


def _require_llm_extra() -> None:
    from samllm.extras import install_hint, missing

    gone = missing("llm")  # found without importing them (importing torch takes seconds)
    if gone:
        raise click.UsageError(
            f"the llm predictor needs samllm's 'llm' extra ({', '.join(gone)} not installed): "
            f"{install_hint('llm')} (or run only the baselines: --predictor cv --predictor ca)"
        ) from None


def _clear(outdir: Path) -> None:
    """Remove what an earlier demo wrote into OUTDIR (OWN); refuse a folder holding anything else."""
    from samllm.store.paths import refuse_foreign

    refuse_foreign(outdir, OWN)
    for name in OWN:
        old = outdir / name
        if old.is_dir():
            shutil.rmtree(old)
        elif old.exists():
            old.unlink()
    outdir.mkdir(parents=True, exist_ok=True)


def _step(steps: list[dict], title: str, args: list[str]) -> None:
    """Run one step and append what ran and its wall time (s) to `steps`."""
    t = time.perf_counter()
    _run(args)
    steps.append(
        {
            "step": title,
            "command": "samllm " + " ".join(args),
            "wall_s": round(time.perf_counter() - t, 3),
        }
    )


def _pipeline(
    src: Path,
    outdir: Path,
    chosen: tuple[str, ...],
    limit: int,
    plots: bool,
    steps: list[dict],
    llm_args: list[str] | None = None,
) -> dict[str, list[str]]:
    """convert -> check -> dataset -> replay (each recording, each predictor) -> evaluate; returns the
    replay files of each predictor."""
    conv = outdir / "converted"
    click.echo(f"== 1. convert {src} into the unified schema", err=True)
    _step(steps, "convert", ["convert", str(src), str(conv)])
    mcaps = sorted(conv.glob("*.mcap"))
    for m in mcaps:
        _step(steps, "check", ["info", str(m), "--check"])
    click.echo("== 2. prediction samples and training texts", err=True)
    _step(steps, "dataset", ["dataset", str(conv), str(outdir / "dataset")])
    click.echo("== 3. replay every recording through " + ", ".join(chosen), err=True)
    lim = ["--limit", str(limit)] if limit > 0 else []
    replays: dict[str, list[str]] = {p: [] for p in chosen}
    for m in mcaps:
        for p in chosen:
            out = outdir / "replay" / f"{m.stem}_{p}.mcap"
            extra = (llm_args or []) if p == "llm" else []
            _step(steps, "replay", ["replay", str(m), str(out), "--predictor", p, *lim, *extra])
            replays[p].append(str(out))
    click.echo("== 4. evaluate (the paper's tables)", err=True)
    files = [f for p in chosen for f in replays[p]]
    eval_args = ["evaluate", *files, "--out", str(outdir / "eval"), *([] if plots else ["--no-plots"])]
    _step(steps, "evaluate", eval_args)
    return replays
