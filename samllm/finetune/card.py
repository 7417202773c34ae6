"""The adapter card: a versioned dataclass saved beside the LoRA weights as `samllm_adapter.json` (as peft
saves its config beside its weights) and checked whenever an adapter is loaded.

It records what is needed to use the adapter correctly: the base model and its hash, the answer format and
its version, the prompt style, the time grid and SAM variant its answers were written with, the dataset and
its sample config, the training stages, and the sha256 of the weights (verified on load). Reading a folder's
card (read_meta) checks the folder against it (verify_adapter: weights hash, peft config, format) before any
weights are loaded; loading them onto the base model is samllm.finetune.adapter's.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from samllm.errors import SamllmError
from samllm.models.embedded import file_sha256
from samllm.timegrid import TimeGrid

META_NAME = "samllm_adapter.json"
META_VERSION = 1
WEIGHTS_NAME = "adapter_model.safetensors"


def card_grid(meta: dict[str, Any]) -> TimeGrid:
    """The time grid an adapter's answers were written for: its card's `time_grid`, else the dataset's
    recorded grid or sample config, else the default (cards written before grids were recorded used it)."""
    ds: dict = meta["dataset"] if isinstance(meta.get("dataset"), dict) else {}
    for source in (meta.get("time_grid"), ds.get("time_grid"), ds.get("sample_config")):
        if isinstance(source, dict):
            return TimeGrid.from_dict(source, f"{META_NAME} time_grid")
    return TimeGrid()


def card_sam_model(meta: dict[str, Any]) -> str:
    """The SAM variant an adapter's SAM parameters were fitted with (card `sam_model`, else the dataset's,
    else samllm.sam.DEFAULT_MODEL, which cards written before it was recorded used)."""
    from samllm import sam

    ds: dict = meta["dataset"] if isinstance(meta.get("dataset"), dict) else {}
    cfg: dict = ds["sample_config"] if isinstance(ds.get("sample_config"), dict) else {}
    for name in (meta.get("sam_model"), ds.get("sam_model"), cfg.get("sam_model")):
        if name is not None:
            if not isinstance(name, str) or name not in sam.MODELS:
                raise SamllmError(f"{META_NAME}: sam_model {name!r} is not one of {', '.join(sam.MODELS)}")
            return name
    return sam.DEFAULT_MODEL


def write_json_atomic(path: Path, data: Any) -> None:
    from samllm.store.atomic import atomic_file

    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")


def read_meta(folder: Path) -> dict:
    """The metadata of an adapter folder.

    Raises:
        SamllmError: not an adapter folder written by `samllm finetune`.
    """
    folder = Path(folder)
    meta_path = folder / META_NAME
    if not meta_path.is_file():
        raise SamllmError(f"{folder}: not a samllm adapter folder ({META_NAME} missing)")
    from samllm import jsontext

    meta = jsontext.read(meta_path)
    if not isinstance(meta, dict):
        raise SamllmError(f"{meta_path}: expected a JSON object")
    for key in ("base_model", "base_model_hash", "format", "config"):
        if key not in meta:
            raise SamllmError(f"{meta_path}: field {key!r} missing")
    if not (folder / WEIGHTS_NAME).is_file():
        raise SamllmError(f"{folder}: adapter weights {WEIGHTS_NAME} missing")
    verify_adapter(folder, meta)
    # Normalised through the card: typed fields checked, time_grid and sam_model filled for older cards.
    return AdapterCard.from_dict(meta, str(meta_path)).to_dict()


def verify_adapter(folder: Path, meta: dict) -> None:
    """Check an adapter folder against its card before any of it is loaded: card version, answer format,
    the weights' sha256, and peft's adapter_config.json (rank, alpha, target modules) against the card.

    A changed `target_modules` would otherwise load silently as the bare base model, and scaled or zeroed
    weights would pass unnoticed.

    Raises:
        SamllmError: naming the file and field that disagree.
    """
    from samllm.prompts.formats import format_names

    meta_path = folder / META_NAME
    version = meta.get("samllm_adapter_version", META_VERSION)
    if not isinstance(version, int) or not 1 <= version <= META_VERSION:
        raise SamllmError(
            f"{meta_path}: samllm_adapter_version {version!r}: this samllm reads versions 1..{META_VERSION}"
        )
    if meta["format"] not in format_names():
        raise SamllmError(f"{meta_path}: format {meta['format']!r} is not one of {', '.join(format_names())}")
    if not isinstance(meta["config"], dict):
        raise SamllmError(f"{meta_path}: field 'config' must be a dict, got {type(meta['config']).__name__}")
    cfg = meta["config"]
    recorded = meta.get("adapter_sha256")
    # integrity fields that are missing are refused, not skipped: a card without the hash would load zeroed
    # weights, one without the targets a changed target_modules (the bare base model, silently)
    if not isinstance(recorded, str) or not recorded.startswith("sha256:"):
        raise SamllmError(
            f"{meta_path}: adapter_sha256 is {'missing' if recorded is None else repr(recorded)[:40]} (the "
            f"sha256 of {WEIGHTS_NAME}, 'sha256:<hex>', that samllm finetune records)"
        )
    targets = cfg.get("targets")
    if not isinstance(targets, list) or not targets or not all(isinstance(t, str) for t in targets):
        raise SamllmError(
            f"{meta_path}: config.targets is {'missing' if targets is None else repr(targets)[:60]} (the "
            "LoRA target modules, a list of names, that samllm finetune records)"
        )
    actual = adapter_sha256(folder)
    if recorded != actual:
        raise SamllmError(
            f"{meta_path}: adapter_sha256 is {str(recorded)[:23]}... but {WEIGHTS_NAME} hashes to "
            f"{actual[:23]}... (changed or damaged weights)"
        )
    _check_peft_config(folder, cfg)
    from samllm.extras import require

    require("llm", "loading an adapter")
    try:
        from safetensors import safe_open

        with safe_open(str(folder / WEIGHTS_NAME), framework="pt") as fh:
            names = list(fh.keys())
    except Exception as exc:  # safetensors raises its own error types for truncated or invalid files
        raise SamllmError(f"{folder / WEIGHTS_NAME}: not a readable safetensors file ({exc})") from None
    if not names:
        raise SamllmError(f"{folder / WEIGHTS_NAME}: holds no tensors")


def _check_peft_config(folder: Path, cfg: dict) -> None:
    """peft's adapter_config.json against the card's config: rank, alpha and target modules."""
    peft_path = folder / "adapter_config.json"
    if not peft_path.is_file():
        raise SamllmError(f"{folder}: adapter_config.json missing")
    from samllm import jsontext

    peft_cfg = jsontext.read(peft_path)
    if not isinstance(peft_cfg, dict):
        raise SamllmError(f"{peft_path}: expected a JSON object")
    for peft_key, card_key in (("r", "rank"), ("lora_alpha", "alpha")):
        for where, d, key in ((peft_path, peft_cfg, peft_key), (folder / META_NAME, cfg, card_key)):
            v = d.get(key)
            if v is not None and (
                isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)
            ):
                raise SamllmError(f"{where}: {key} is {str(v)[:40]!r}, not a number")
        if (
            card_key in cfg
            and peft_cfg.get(peft_key) is not None
            and float(peft_cfg[peft_key]) != float(cfg[card_key])
        ):
            raise SamllmError(
                f"{peft_path}: {peft_key} is {peft_cfg[peft_key]!r} but the card's {card_key} is "
                f"{cfg[card_key]!r}"
            )
    targets = peft_cfg.get("target_modules")
    if not isinstance(targets, list) or sorted(map(str, targets)) != sorted(cfg["targets"]):
        raise SamllmError(
            f"{peft_path}: target_modules is {targets!r} but the card's targets are {cfg['targets']!r}"
        )


def training_stages(meta: dict) -> list[dict]:
    """The training records of every stage that produced an adapter, first stage first (a warm-started
    adapter's metadata nests the metadata of the adapter it started from under "init_adapter")."""
    stages = []
    node: dict | None = meta
    while node:
        if node.get("training"):
            stages.append(node["training"])
        node = node.get("init_adapter")
    return stages[::-1]


def adapter_sha256(folder: Path) -> str:
    return "sha256:" + file_sha256(Path(folder) / WEIGHTS_NAME)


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
