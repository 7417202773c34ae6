"""`samllm import lcllm FILE OUTDIR` and `samllm export lcllm SAMPLES OUT`: LC-LLM's released text data in
and out."""

from __future__ import annotations

import json
from pathlib import Path

import click

from samllm.cli.types import SEED
from samllm.prompts.render import PROMPT_STYLES

_IMPORT_EPILOG = """\b
Examples:
  samllm import lcllm llama_val_surrounding_thought.json lcllm-val/
  samllm predict lcllm-val/samples.parquet --predictor cv --out cv.parquet
  samllm evaluate cv.parquet --against lcllm-val/samples.parquet
"""


@click.group("import")
def import_group() -> None:
    """Import samples from other tools' data."""


@import_group.command("lcllm", epilog=_IMPORT_EPILOG)
@click.argument("file", type=click.Path(path_type=Path, exists=True, dir_okay=False))
@click.argument("outdir", type=click.Path(path_type=Path, file_okay=False))
@click.option(
    "--recording-id", default=None, help="Id given to the scenes' recording (default: the file's stem)."
)
@click.option(
    "--split",
    type=click.Choice(["auto", "train", "val", "test"]),
    default="auto",
    show_default=True,
    help="Split of every scene; auto: from the file name (train/val/test), else by scene, seeded.",
)
@click.option("--sam-model", default=None, help="SAM variant fitted to the lane changes' truth points.")
@click.option(
    "--prompt-style",
    type=click.Choice(PROMPT_STYLES),
    default="samllm",
    show_default=True,
    help="Wording of the prompts in samples.parquet and the JSONL files.",
)
@click.option("--seed", type=SEED, default=0, show_default=True, help="Seed of the split by scene.")
@click.option(
    "--skip-bad",
    is_flag=True,
    help="Leave malformed scenes out (listed on stderr, exit 0) instead of stopping.",
)
def import_lcllm_cmd(
    file: Path,
    outdir: Path,
    recording_id: str | None,
    split: str,
    sam_model: str | None,
    prompt_style: str,
    seed: int,
    skip_bad: bool,
) -> None:
    """Parse LC-LLM scenes (a JSON array or JSON lines of {"text": "<s>[INST] ..."}) into OUTDIR as a
    samllm dataset: samples.parquet, jsonl/<format>/<split>.jsonl and stats.json.

    Fields LC-LLM does not give are null (see the README); the known ay = -ax defect is detected, stored
    as a null ay and counted. A malformed scene stops the import with FILE:LINE and what is wrong.
    """
    from samllm.dataset import import_lcllm, write_dataset
    from samllm.store.paths import refuse_overlap

    refuse_overlap(outdir, [file])

    table, stats, errors = import_lcllm(file, recording_id, split, sam_model, prompt_style, seed, skip_bad)
    for e in errors:
        click.echo(f"skipped: {e}", err=True)
    write_dataset(table, stats, outdir)
    by = stats["by_intention"]
    click.echo(
        f"{stats['samples']} scenes (keep {by['keep']}, left {by['left']}, right {by['right']}) from {file} "
        f"-> {outdir}"
    )
    n_def = stats["defects"]["ay_equals_minus_ax"]
    if n_def:
        click.echo(
            f"defect: ay = -ax in {n_def} of {stats['samples']} scenes (LC-LLM's known generation bug): "
            "ay stored as null"
        )
    if stats["sam_fit"]["failed"]:
        click.echo(f"SAM fit failed for {stats['sam_fit']['failed']} lane change(s): no answer_sam for them")
    if errors:
        click.echo(f"{len(errors)} malformed scene(s) skipped")


@click.group("export")
def export_group() -> None:
    """Export samples in other tools' formats."""


@export_group.command("lcllm")
@click.argument("samples", type=click.Path(path_type=Path, exists=True))
@click.argument("out", type=click.Path(path_type=Path, dir_okay=False))
@click.option(
    "--split",
    type=click.Choice(["all", "train", "val", "test"]),
    default="all",
    show_default=True,
    help="Only the samples of this split.",
)
def export_lcllm_cmd(samples: Path, out: Path, split: str) -> None:
    """Write SAMPLES (a dataset folder or its samples.parquet) as LC-LLM's released data: a JSON array of
    {"text": ...} records in Llama-2 chat format (LC-LLM's system text, scene wording, thought and 4-point
    answer)."""
    import pyarrow.compute as pc

    from samllm.errors import SourceError
    from samllm.predictors.run import read_samples, samples_path
    from samllm.prompts.lcllm import record_text
    from samllm.store.atomic import atomic_file
    from samllm.store.paths import refuse_overlap

    refuse_overlap(out, [samples_path(samples)])
    table = read_samples(samples)
    if split != "all":
        if "split" not in table.column_names:
            raise SourceError("has no split column", samples)
        table = table.filter(pc.equal(table.column("split"), split))
    rows = [r for r in table.to_pylist() if r.get("intention") is not None and r.get("ans4_x") is not None]
    with atomic_file(out) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump([{"text": record_text(r)} for r in rows], fh, ensure_ascii=False, indent=1)
        fh.write("\n")
    click.echo(f"{len(rows)} scenes -> {out}")
