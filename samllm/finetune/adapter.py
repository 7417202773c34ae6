"""Adapters on their base model: loading a self-describing adapter folder onto the base it was trained on,
after its card (samllm.finetune.card: the metadata written next to the LoRA weights, read and checked there)
agrees with the base and the answer format."""

from __future__ import annotations

from pathlib import Path

from samllm.errors import SamllmError

# The card's names, kept importable from here (callers and tests import them from samllm.finetune.adapter).
from samllm.finetune.card import (  # noqa: F401
    META_NAME,
    META_VERSION,
    WEIGHTS_NAME,
    adapter_sha256,
    card_grid,
    card_sam_model,
    read_meta,
    training_stages,
    verify_adapter,
    write_json_atomic,
)
from samllm.models import LoadedModel, ModelConfig, load_base


def format_version(fmt: str) -> str | None:
    """The version of answer format `fmt` (samllm.prompts.formats; None for an unknown format)."""
    from samllm.prompts.formats import format_names, get_format

    return str(get_format(fmt).version) if fmt in format_names() else None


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
