"""Load a base causal LM and its tokenizer from a ModelConfig, with a content hash identifying the weights."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any, cast

from samllm.errors import SamllmError
from samllm.models.config import DEFAULT_MODEL, TINY_MODEL, ModelConfig, resolve_device, resolve_dtype
from samllm.models.embedded import HF_ID, cache_root, ensure_cached, file_sha256

WEIGHT_SUFFIXES = (".safetensors", ".bin", ".pt", ".gguf")


@dataclasses.dataclass
class LoadedModel:
    """A loaded base model.

    Attributes:
        model: the transformers causal LM (eval mode, on `device`).
        tokenizer: its tokenizer (pad token set; padding side is chosen by the caller).
        model_id: the id the user gave (`ModelConfig.model`), or the hub id for the embedded default.
        model_hash: "sha256:<hex>" over the weight files (the GGUF file for the embedded default).
        folder: the local folder the weights were read from.
        device: the resolved device string; dtype: the torch dtype name ("bfloat16", ...).
    """

    model: Any
    tokenizer: Any
    model_id: str
    model_hash: str
    folder: Path
    device: str
    dtype: str


def folder_hash(folder: Path) -> str:
    """sha256 over the names and contents of a folder's weight files and config.json, cached by size/mtime."""
    files = sorted(
        p
        for p in folder.iterdir()
        if p.is_file() and (p.suffix in WEIGHT_SUFFIXES or p.name == "config.json")
    )
    if not any(p.suffix in WEIGHT_SUFFIXES for p in files):
        raise SamllmError(f"{folder}: no weight files (*.safetensors, *.bin) in this model folder")
    key = [(p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in files]
    memo = cache_root() / "hashes" / (hashlib.sha1(str(folder.resolve()).encode()).hexdigest() + ".json")
    try:
        record = json.loads(memo.read_text())
        if record.get("key") == [list(k) for k in key]:
            return record["hash"]
    except (OSError, json.JSONDecodeError):
        pass
    h = hashlib.sha256()
    for p in files:
        h.update(p.name.encode() + b"\0" + file_sha256(p).encode() + b"\n")
    digest = "sha256:" + h.hexdigest()
    try:
        memo.parent.mkdir(parents=True, exist_ok=True)
        memo.write_text(json.dumps({"key": key, "hash": digest}))
    except OSError:
        pass  # a read-only cache only costs a re-hash next time
    return digest


def _resolve_folder(cfg: ModelConfig) -> tuple[Path, str, str]:
    """(folder, model id to record, model hash) for a configuration."""
    if cfg.model == DEFAULT_MODEL:
        folder, sha = ensure_cached(progress=True)
        return folder, HF_ID, "sha256:" + sha
    if cfg.model == TINY_MODEL:
        from samllm.models.tiny import ensure_tiny_folder

        folder = ensure_tiny_folder()
        return folder, TINY_MODEL, folder_hash(folder)
    if cfg.is_local_folder():
        folder = Path(cfg.model).expanduser().resolve()
        return folder, str(folder), folder_hash(folder)
    try:
        from huggingface_hub import snapshot_download

        folder = Path(snapshot_download(cfg.model, local_files_only=not cfg.allow_download))
    except Exception as exc:  # the hub raises several unrelated classes for "not cached" / "no such id"
        raise SamllmError(
            f"model {cfg.model!r}: not a local folder and not in the Hugging Face cache "
            f"({type(exc).__name__}); download it first or pass a local folder"
        ) from exc
    return folder, cfg.model, folder_hash(folder)


def load_base(cfg: ModelConfig | None = None) -> LoadedModel:
    """Load the base model and tokenizer of `cfg` (default: the embedded SmolLM2-135M-Instruct).

    CUDA and bf16 are used when present ("auto"); the model is returned in eval mode.

    Raises:
        SamllmError: the model cannot be found or has no weights.
    """
    from transformers import AutoModelForCausalLM, AutoTokenizer

    cfg = cfg or ModelConfig()
    device = resolve_device(cfg.device)
    dtype = resolve_dtype(cfg.dtype, device)
    folder, model_id, model_hash = _resolve_folder(cfg)
    # Never run code shipped inside a model folder (custom modelling files): trust_remote_code=False.
    tokenizer = AutoTokenizer.from_pretrained(str(folder), trust_remote_code=False)
    if tokenizer.pad_token is None:
        tokenizer.pad_token = tokenizer.eos_token
    model = AutoModelForCausalLM.from_pretrained(str(folder), dtype=dtype, trust_remote_code=False)
    # transformers' stubs type .to differently from release to release; a device string is valid
    cast(Any, model).to(device)
    model.eval()
    if model.generation_config.pad_token_id is None:
        model.generation_config.pad_token_id = tokenizer.pad_token_id
    return LoadedModel(
        model=model,
        tokenizer=tokenizer,
        model_id=model_id,
        model_hash=model_hash,
        folder=folder,
        device=device,
        dtype=str(dtype).removeprefix("torch."),
    )


def torch_threads_hint() -> int:
    """Threads torch uses now (for logs)."""
    import torch

    return torch.get_num_threads()
