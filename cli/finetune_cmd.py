"""`samllm finetune DATASET OUTDIR`: LoRA fine-tuning on a dataset's texts for one answer format."""

from __future__ import annotations

import shlex
import sys
from typing import TYPE_CHECKING, Any

import click

from samllm.cli.types import BATCH, SEED, THREADS, between, count
from samllm.prompts.formats import format_names

if TYPE_CHECKING:
    from samllm.finetune import FinetuneConfig


@click.command("finetune")
@click.argument("dataset", type=click.Path(exists=True))
@click.argument("outdir", type=click.Path())
@click.option(
    "--format",
    "fmt",
    type=click.Choice(list(format_names())),
    default="sam",
    show_default=True,
    help="Answer format learned: sam (intention + 4 SAM parameters), sam_cv / sam_ca (keep-lane x as the "
    "offset from constant velocity / acceleration), lc4 / lc20 (4 or 20 trajectory points).",
)
@click.option(
    "--train-splits",
    default="train",
    show_default=True,
    help="Comma-separated dataset splits to train on (val is always the validation split).",
)
@click.option(
    "--model",
    default="smollm2-135m-instruct",
    show_default=True,
    help="Base model: the embedded default, a Hugging Face id or a local folder.",
)
@click.option("--dtype", default="auto", show_default=True, help="auto | float32 | bfloat16 | float16")
@click.option(
    "--device",
    default="auto",
    show_default=True,
    help="torch device: auto (cuda when present, else cpu), cpu, cuda, cuda:1, mps.",
)
@click.option(
    "--rank",
    type=count(1, 1024),
    default=64,
    show_default=True,
    help="LoRA rank r (size of the low-rank update).",
)
@click.option(
    "--alpha",
    type=between(0, 1e4, min_open=True),
    default=16.0,
    show_default=True,
    help="LoRA alpha (the update is scaled by alpha / rank).",
)
@click.option(
    "--dropout",
    type=between(0, 1, max_open=True),
    default=0.05,
    show_default=True,
    help="LoRA dropout probability on the adapted layers.",
)
@click.option(
    "--targets", default="q_proj,k_proj,v_proj,o_proj", show_default=True, help="Comma-separated modules."
)
@click.option(
    "--lr",
    type=between(0, 1, min_open=True),
    default=5e-4,
    show_default=True,
    help="Peak learning rate (AdamW).",
)
@click.option(
    "--schedule",
    type=click.Choice(["cosine", "linear", "constant"]),
    default="cosine",
    show_default=True,
    help="Learning-rate decay after the warm-up.",
)
@click.option("--warmup-steps", type=count(0), default=None, help="Default: 5% of the steps.")
@click.option(
    "--epochs",
    type=between(0, 1000, min_open=True),
    default=1.0,
    show_default=True,
    help="Passes over the training samples (fractions allowed, e.g. 0.5).",
)
@click.option("--batch-size", type=BATCH, default=4, show_default=True, help="Samples per micro-batch.")
@click.option(
    "--grad-accum",
    type=count(1, 4096),
    default=1,
    show_default=True,
    help="Micro-batches per optimizer step (effective batch = batch size x this).",
)
@click.option(
    "--max-length",
    type=count(16, 131072),
    default=1024,
    show_default=True,
    help="Longer samples are dropped (counted).",
)
@click.option(
    "--max-steps",
    type=count(1),
    default=None,
    help="Stop after this many optimizer steps (default: the full epochs).",
)
@click.option(
    "--max-train-samples",
    type=count(1),
    default=None,
    help="Train on at most this many samples (a quick run; default: all).",
)
@click.option(
    "--gradient-checkpointing/--no-gradient-checkpointing",
    default=False,
    show_default=True,
    help="Recompute activations in the backward pass: less memory, about 30 % slower.",
)
@click.option(
    "--frozen-layers",
    type=count(0),
    default=0,
    show_default=True,
    help="Do not train the LoRA weights of the first N decoder layers (kept from --init-adapter, or a fresh "
    "adapter's zero update there): the backward pass stops at layer N. Half the layers frozen: 0.72x the CPU "
    "per step.",
)
@click.option(
    "--seed",
    type=SEED,
    default=0,
    show_default=True,
    help="Seed of the LoRA initialisation, shuffling and dropout.",
)
@click.option(
    "--threads",
    type=THREADS,
    default=None,
    help="torch CPU threads (default: torch's choice, usually the core count).",
)
@click.option(
    "--eval-every", type=count(1), default=None, help="Steps between validations (default: each epoch)."
)
@click.option(
    "--eval-samples",
    type=count(0),
    default=64,
    show_default=True,
    help="Val samples scored for the loss (evenly spaced over the val split).",
)
@click.option(
    "--eval-generate",
    type=count(0),
    default=8,
    show_default=True,
    help="Val samples generated for the parse rate and intention accuracy (evenly spaced).",
)
@click.option(
    "--checkpoint-every",
    type=count(1),
    default=50,
    show_default=True,
    help="Optimizer steps between checkpoints in OUTDIR (for --resume).",
)
@click.option(
    "--save-dtype",
    type=click.Choice(["float16", "bfloat16", "float32"]),
    default="float16",
    show_default=True,
    help="dtype of the saved adapter weights.",
)
@click.option(
    "--lc-oversample",
    type=count(1, 100),
    default=1,
    show_default=True,
    help="Repeat each lane-change sample this many times per epoch.",
)
@click.option(
    "--init-adapter",
    type=click.Path(exists=True),
    default=None,
    help="Warm-start from this adapter folder (a second training stage).",
)
@click.option(
    "--prompt-style",
    type=click.Choice(["samllm", "lcllm"]),
    default=None,
    help="Wording the dataset's prompts must have (default: whichever they have); recorded in the adapter.",
)
@click.option(
    "--resume", is_flag=True, help="Continue from the newest checkpoint in OUTDIR (its config is used)."
)
@click.option(
    "--progress/--no-progress",
    default=True,
    help="Progress bar with the loss on stderr (hidden by samllm -q).",
)
@click.pass_context
def finetune(
    ctx: click.Context,
    dataset,
    outdir,
    fmt,
    train_splits,
    model,
    dtype,
    device,
    rank,
    alpha,
    dropout,
    targets,
    lr,
    schedule,
    warmup_steps,
    epochs,
    batch_size,
    grad_accum,
    max_length,
    max_steps,
    max_train_samples,
    gradient_checkpointing,
    frozen_layers,
    seed,
    threads,
    eval_every,
    eval_samples,
    eval_generate,
    checkpoint_every,
    save_dtype,
    lc_oversample,
    init_adapter,
    prompt_style,
    resume,
    progress,
):
    """LoRA-fine-tune a base model on DATASET (a `samllm dataset` folder) and write an adapter to OUTDIR."""
    from samllm.finetune import finetune as run

    cfg = _config(ctx.params)
    # The card's "reproduce with" line: a resumed run is reproduced by the command without --resume.
    command = "samllm " + " ".join(shlex.quote(a) for a in sys.argv[1:] if a != "--resume")
    meta = run(dataset, outdir, cfg, resume=resume, progress=progress, command=command)
    t = meta["training"]
    click.echo(
        f"adapter written to {outdir}: {t['steps']} steps, final loss {t['final_train_loss']:.4f}, "
        f"val loss {t['val_loss']}, val parse rate {t['val_parse_rate']}, "
        f"{t['cpu_hours']:.3f} CPU-h, peak RSS {t['peak_rss_mb']:.0f} MB"
    )


# FinetuneConfig fields that take the option's value as it is.
_AS_GIVEN = (
    "model",
    "dtype",
    "device",
    "rank",
    "alpha",
    "dropout",
    "lr",
    "schedule",
    "warmup_steps",
    "epochs",
    "batch_size",
    "grad_accum",
    "max_length",
    "max_steps",
    "max_train_samples",
    "gradient_checkpointing",
    "frozen_layers",
    "seed",
    "threads",
    "eval_every",
    "eval_samples",
    "eval_generate",
    "checkpoint_every",
    "save_dtype",
    "lc_oversample",
    "init_adapter",
    "prompt_style",
)


def _config(p: dict[str, Any]) -> FinetuneConfig:
    """The FinetuneConfig of the command's options `p` (click's parameter values by name)."""
    from samllm.finetune import FinetuneConfig

    return FinetuneConfig(
        format=p["fmt"],
        train_splits=tuple(s.strip() for s in p["train_splits"].split(",") if s.strip()),
        targets=tuple(t.strip() for t in p["targets"].split(",") if t.strip()),
        **{name: p[name] for name in _AS_GIVEN},
    )
