"""The full fine-tuning configuration, saved in every output folder and checkpoint."""

from __future__ import annotations

import dataclasses
from typing import Any

from samllm.errors import SamllmError
from samllm.models.config import DEFAULT_MODEL, DTYPES
from samllm.prompts.formats import format_names
from samllm.prompts.render import PROMPT_STYLES


@dataclasses.dataclass
class FinetuneConfig:
    """LoRA fine-tuning settings. Defaults follow the paper (LoRA r = 64 on q/k/v/o projections);
    alpha 16, dropout 0.05 and lr 5e-4 follow LC-LLM, whose recipe SAM-LLM reuses.

    Lengths are in tokens; `lr` is the peak learning rate after `warmup_steps` (or `warmup_ratio` of
    all optimizer steps when warmup_steps is None); `batch_size` is per micro-batch, the optimizer steps
    every `grad_accum` micro-batches. `max_steps` caps the number of optimizer steps (None: full epochs).
    `shared_prefix` runs the system prompt, identical in every sample, once per micro-batch (same loss and
    gradients, less compute; off with gradient checkpointing). `train_splits` names the dataset splits
    trained on (e.g. train,test when a separate set of recordings is held out for evaluation).
    `lc_oversample` repeats every lane-change sample (intention 1 or 2) that many times per epoch, against
    the keep-lane majority. `init_adapter` warm-starts the LoRA weights from an adapter folder (a second
    training stage); its base model must match (its answer format may differ). `prompt_style` is the
    wording the dataset's JSONL must have (None: whichever it has); the adapter records it.
    """

    model: str = DEFAULT_MODEL
    dtype: str = "auto"
    device: str = "auto"
    format: str = "sam"
    prompt_style: str | None = None
    train_splits: tuple[str, ...] = ("train",)
    rank: int = 64
    alpha: float = 16.0
    dropout: float = 0.05
    targets: tuple[str, ...] = ("q_proj", "k_proj", "v_proj", "o_proj")
    lr: float = 5e-4
    weight_decay: float = 0.0
    warmup_steps: int | None = None
    warmup_ratio: float = 0.05
    schedule: str = "cosine"
    epochs: float = 1.0
    batch_size: int = 4
    grad_accum: int = 1
    max_length: int = 1024
    max_steps: int | None = None
    max_train_samples: int | None = None
    max_grad_norm: float = 1.0
    gradient_checkpointing: bool = False
    frozen_layers: int = 0
    shared_prefix: bool = True
    lc_oversample: int = 1
    init_adapter: str | None = None
    seed: int = 0
    threads: int | None = None
    log_every: int = 1
    eval_every: int | None = None
    eval_samples: int = 64
    eval_generate: int = 8
    eval_max_new_tokens: int | None = None
    checkpoint_every: int = 50
    keep_checkpoints: int = 2
    save_dtype: str = "float16"

    def __post_init__(self) -> None:
        self.targets = tuple(self.targets)
        self.train_splits = tuple(self.train_splits)
        checks = [
            (
                self.format in format_names(),
                f"format {self.format!r} is not one of {', '.join(format_names())}",
            ),
            (
                self.prompt_style in (None, *PROMPT_STYLES),
                f"prompt_style {self.prompt_style!r} is not one of {', '.join(PROMPT_STYLES)}",
            ),
            (self.dtype in DTYPES, f"dtype {self.dtype!r} is not one of {', '.join(DTYPES)}"),
            (
                self.save_dtype in ("float32", "float16", "bfloat16"),
                f"save_dtype {self.save_dtype!r} invalid",
            ),
            (self.schedule in ("cosine", "linear", "constant"), f"schedule {self.schedule!r} invalid"),
            (self.rank >= 1, "rank must be >= 1"),
            (self.batch_size >= 1 and self.grad_accum >= 1, "batch_size and grad_accum must be >= 1"),
            (self.lr > 0, "lr must be > 0"),
            (self.epochs > 0, "epochs must be > 0"),
            (self.max_length >= 16, "max_length must be >= 16 tokens"),
            (0 <= self.dropout < 1, "dropout must be in [0, 1)"),
            (len(self.targets) > 0, "targets must name at least one module"),
            (self.lc_oversample >= 1, "lc_oversample must be >= 1"),
            (
                not isinstance(self.frozen_layers, bool) and self.frozen_layers >= 0,
                "frozen_layers must be >= 0",
            ),
        ]
        for ok, msg in checks:
            if not ok:
                raise SamllmError(f"finetune config: {msg}")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["targets"] = list(self.targets)
        d["train_splits"] = list(self.train_splits)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FinetuneConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise SamllmError(f"finetune config: unknown keys {sorted(unknown)}")
        return cls(**d)


def default_max_new_tokens(fmt: str) -> int:
    """Generation budget per answer format (the 20-point answer is about twice as long)."""
    from samllm.prompts.formats import get_format

    return get_format(fmt).max_new_tokens
