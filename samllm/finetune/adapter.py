"""Self-describing adapter folders: the metadata written next to the LoRA weights, and checked loading."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from samllm.errors import SamllmError
from samllm.models import LoadedModel, ModelConfig, load_base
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


def format_version(fmt: str) -> str | None:
    """The version of answer format `fmt` (samllm.prompts.formats; None for an unknown format)."""
    from samllm.prompts.formats import format_names, get_format

    return str(get_format(fmt).version) if fmt in format_names() else None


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
    from samllm.finetune.card import AdapterCard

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


def training_total(meta: dict) -> dict:
    """Steps, epochs, CPU-hours and wall time summed over all stages; peak RSS the largest of any stage."""
    st = training_stages(meta)
    return {
        "stages": len(st),
        "steps": sum(s["steps"] for s in st),
        "epochs": sum(s["epochs"] for s in st),
        "cpu_hours": sum(s["cpu_hours"] for s in st),
        "wall_s": sum(s["wall_s"] for s in st),
        "peak_rss_mb": max(s["peak_rss_mb"] for s in st),
    }


def adapter_sha256(folder: Path) -> str:
    return "sha256:" + file_sha256(Path(folder) / WEIGHTS_NAME)


def check_compatible(meta: dict, folder: Path, base: LoadedModel, expected_format: str | None) -> None:
    """Raise SamllmError when the adapter does not belong to this base model or answer format."""
    if base.model_hash != meta["base_model_hash"]:
        raise SamllmError(
            f"{folder}: adapter was trained on base model {meta.get('base_model_id', meta['base_model'])} "
            f"({meta['base_model_hash'][:19]}...), but the loaded base is {base.model_id} "
            f"({base.model_hash[:19]}...)"
        )
    if expected_format is not None and meta["format"] != expected_format:
        raise SamllmError(
            f"{folder}: adapter answers in format {meta['format']!r}, but {expected_format!r} was requested"
        )
    current = format_version(meta["format"])
    if current is not None and meta.get("format_version") not in (None, current):
        raise SamllmError(
            f"{folder}: adapter was trained on answer format {meta['format']} version "
            f"{meta['format_version']}, this samllm writes version {current}; retrain the adapter"
        )


def load_adapter(
    folder: str | Path,
    *,
    model: ModelConfig | None = None,
    base: LoadedModel | None = None,
    expected_format: str | None = None,
    merge: bool = False,
) -> tuple[LoadedModel, dict]:
    """Load an adapter folder onto its base model, after checking base hash and answer format.

    Args:
        folder: a folder written by `samllm finetune` (or a checkpoint inside one).
        model: base model configuration; default: the base recorded in the adapter's metadata, with
            device/dtype "auto".
        base: an already loaded base model to reuse (then `model` is ignored).
        expected_format: raise unless the adapter answers in this format.
        merge: merge the LoRA weights into the base (faster generation; logits match to ~5e-5).

    Returns:
        (LoadedModel whose .model is the adapted model in eval mode, metadata dict)
    """
    from peft import PeftModel

    folder = Path(folder)
    meta = read_meta(folder)
    if base is None:
        from samllm.models.loading import _resolve_folder

        cfg = model or ModelConfig(model=meta["base_model"])
        # The base model's hash is checked before transformers reads anything of its folder.
        _, model_id, model_hash = _resolve_folder(cfg)
        if model_hash != meta["base_model_hash"]:
            raise SamllmError(
                f"{folder}: adapter was trained on base model "
                f"{meta.get('base_model_id', meta['base_model'])} "
                f"({str(meta['base_model_hash'])[:19]}...), but {model_id} is {model_hash[:19]}..."
            )
        base = load_base(cfg)
    check_compatible(meta, folder, base, expected_format)
    try:
        peft_model = PeftModel.from_pretrained(base.model, str(folder), is_trainable=False)
    except (RuntimeError, ValueError, KeyError) as exc:  # shapes that do not fit the base, bad config values
        raise SamllmError(
            f"{folder}: adapter weights do not fit base model {base.model_id}: "
            f"{str(exc).splitlines()[0][:300]}"
        ) from None
    adapted = peft_model.merge_and_unload() if merge else peft_model
    adapted.eval()
    meta = dict(meta, adapter_path=str(folder.resolve()), adapter_sha256=adapter_sha256(folder))
    loaded = LoadedModel(
        model=adapted,
        tokenizer=base.tokenizer,
        model_id=base.model_id,
        model_hash=base.model_hash,
        folder=base.folder,
        device=base.device,
        dtype=base.dtype,
    )
    return loaded, meta
