"""The adapter card: a versioned dataclass saved beside the LoRA weights as `samllm_adapter.json` (as peft
saves its config beside its weights) and checked whenever an adapter is loaded.

It records what is needed to use the adapter correctly: the base model and its hash, the answer format and
its version, the prompt style, the time grid and SAM variant its answers were written with, the dataset and
its sample config, the training stages, and the sha256 of the weights (verified on load).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from samllm.errors import SamllmError
from samllm.finetune.adapter import (
    META_NAME,
    META_VERSION,
    card_grid,
    card_sam_model,
    read_meta,
    training_stages,
    verify_adapter,
    write_json_atomic,
)
from samllm.timegrid import TimeGrid

_KNOWN = (
    "samllm_adapter_version",
    "base_model",
    "base_model_id",
    "base_model_hash",
    "format",
    "format_version",
    "prompt_style",
    "time_grid",
    "sam_model",
    "dataset",
    "config",
    "init_adapter",
    "training",
    "adapter_sha256",
    "adapter_dtype",
    "adapter_bytes",
)


@dataclass
class AdapterCard:
    """What an adapter folder says about itself (`samllm_adapter.json`).

    Attributes:
        base_model: the base model's name (samllm's) or Hugging Face id; base_model_id: its resolved id.
        base_model_hash: sha256 of the base model's weights (checked before the base is loaded).
        format, format_version: the answer format the adapter writes, and its version when trained.
        config: the FinetuneConfig it was trained with (rank, alpha, targets, ...).
        prompt_style: wording of the scenes it was trained on.
        time_grid: the times its answers are written for (history, gap, horizon).
        sam_model: the SAM variant of its lane-change parameters.
        dataset: the training dataset (id, files, sample config, simulation summary).
        init_adapter: the card of the adapter it was warm-started from (None: trained from the base).
        training: this stage's record (steps, epochs, loss, wall time, ...).
        adapter_sha256: sha256 of adapter_model.safetensors; adapter_dtype / adapter_bytes: its dtype and
            size.
        version: the card's own version (samllm_adapter_version).
        extra: fields this samllm does not know, kept as they are when the card is saved again.
    """

    base_model: str
    base_model_hash: str
    format: str
    config: dict[str, Any]
    base_model_id: str | None = None
    format_version: str | None = None
    prompt_style: str = "samllm"
    time_grid: TimeGrid = field(default_factory=TimeGrid)
    sam_model: str = "consistent"
    dataset: dict[str, Any] = field(default_factory=dict)
    init_adapter: dict[str, Any] | None = None
    training: dict[str, Any] | None = None
    adapter_sha256: str | None = None
    adapter_dtype: str | None = None
    adapter_bytes: int | None = None
    version: int = META_VERSION
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = META_NAME) -> AdapterCard:
        """The card of a parsed `samllm_adapter.json`; cards written before `time_grid`/`sam_model` were
        recorded get them from their dataset's sample config (else the defaults they were trained with).

        Raises:
            SamllmError: a field missing or of the wrong type, naming it.
        """
        if not isinstance(d, dict):
            raise SamllmError(f"{where}: expected a JSON object")
        for key in ("base_model", "base_model_hash", "format", "config"):
            if key not in d:
                raise SamllmError(f"{where}: field {key!r} missing")
        types = {
            "base_model": str,
            "base_model_hash": str,
            "format": str,
            "config": dict,
            "base_model_id": str,
            "prompt_style": str,
            "dataset": dict,
            "init_adapter": dict,
            "training": dict,
            "adapter_sha256": str,
            "adapter_dtype": str,
            "adapter_bytes": int,
            "samllm_adapter_version": int,
        }
        for key, typ in types.items():
            if d.get(key) is not None and (not isinstance(d[key], typ) or isinstance(d[key], bool)):
                raise SamllmError(f"{where}: field {key!r} must be a {typ.__name__}, got {d[key]!r:.60}")
        version = d.get("samllm_adapter_version", META_VERSION)
        if not 1 <= version <= META_VERSION:
            raise SamllmError(
                f"{where}: samllm_adapter_version {version!r}: this samllm reads versions 1..{META_VERSION}"
            )
        fv = d.get("format_version")
        return cls(
            base_model=d["base_model"],
            base_model_hash=d["base_model_hash"],
            format=d["format"],
            config=d["config"],
            base_model_id=d.get("base_model_id"),
            format_version=None if fv is None else str(fv),
            prompt_style=d.get("prompt_style") or "samllm",
            time_grid=card_grid(d),
            sam_model=card_sam_model(d),
            dataset=d.get("dataset") or {},
            init_adapter=d.get("init_adapter"),
            training=d.get("training"),
            adapter_sha256=d.get("adapter_sha256"),
            adapter_dtype=d.get("adapter_dtype"),
            adapter_bytes=d.get("adapter_bytes"),
            version=version,
            extra={k: v for k, v in d.items() if k not in _KNOWN},
        )

    def to_dict(self) -> dict[str, Any]:
        """The JSON form written to `samllm_adapter.json` (unknown fields of a loaded card kept)."""
        out: dict[str, Any] = {"samllm_adapter_version": self.version}
        for f in dataclasses.fields(self):
            if f.name in ("version", "extra"):
                continue
            value = getattr(self, f.name)
            out[f.name] = value.to_dict() if isinstance(value, TimeGrid) else value
        out.update(self.extra)
        return out

    @classmethod
    def load(cls, folder: str | Path) -> AdapterCard:
        """Read and check the card of an adapter folder (weights hash, peft config, format: see
        samllm.finetune.adapter.verify_adapter).

        Raises:
            SamllmError: naming the file and field that is wrong.
        """
        return cls.from_dict(read_meta(Path(folder)), str(Path(folder) / META_NAME))

    def save(self, folder: str | Path) -> Path:
        """Write `samllm_adapter.json` into `folder` atomically."""
        path = Path(folder) / META_NAME
        write_json_atomic(path, self.to_dict())
        return path

    def check(self, folder: str | Path) -> None:
        """Check `folder`'s weights and peft config against this card.

        Raises:
            SamllmError: naming the field that disagrees.
        """
        verify_adapter(Path(folder), self.to_dict())

    def model_card(self) -> str:
        """A short Markdown description (what a model hub's README says), from the card's fields."""
        g = self.time_grid
        stages = training_stages(self.to_dict())
        lines = [
            f"# samllm adapter ({self.format})",
            "",
            f"- Base model: {self.base_model_id or self.base_model} (`{self.base_model_hash[:19]}...`)",
            f"- Answer format: {self.format} v{self.format_version or '?'}, prompt style {self.prompt_style}",
            f"- Time grid: {g.describe()}; SAM variant: {self.sam_model}",
            f"- LoRA: rank {self.config.get('rank')}, alpha {self.config.get('alpha')}, "
            f"targets {', '.join(self.config.get('targets') or [])}",
            f"- Dataset: {self.dataset.get('id', 'unknown')} "
            f"({self.dataset.get('train_samples', '?')} training samples)",
            f"- Training: {len(stages)} stage(s), {sum(s.get('steps', 0) for s in stages)} steps",
            f"- Weights: `{(self.adapter_sha256 or 'not recorded')[:23]}...`",
        ]
        if self.dataset.get("simulation"):
            lines.append(f"- Data: {self.dataset['simulation']}")
        return "\n".join(lines) + "\n"

    def __str__(self) -> str:
        return json.dumps(self.to_dict(), indent=2)
