"""Write a loaded Llama-architecture model (LoRA merged) as a GGUF file that llama.cpp runs.

Used by the llama.cpp backend (samllm.models.llamacpp): the model samllm has loaded, adapter merged, is
written once in float32 (exact weights) or Q8_0 (llama.cpp's 8-bit blocks of 32 with one scale each), with
the tokenizer's vocabulary and merges so llama.cpp accepts the file. samllm keeps tokenizing and
detokenizing with the transformers tokenizer, so the token ids are the same on both backends.

The tensor layout follows llama.cpp's own converter (convert_hf_to_gguf.py, `LlamaModel`): names
`blk.N.attn_q` ..., the query and key projections permuted from the rotate-half order of transformers to
the interleaved order of GGUF, embeddings tied when the model ties them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from samllm.errors import SamllmError

#: GGUF weight types the exporter writes: float32 (exact) or Q8_0.
QTYPES = ("f32", "q8_0")

_LAYER_TENSORS = {
    "input_layernorm": "attn_norm",
    "self_attn.q_proj": "attn_q",
    "self_attn.k_proj": "attn_k",
    "self_attn.v_proj": "attn_v",
    "self_attn.o_proj": "attn_output",
    "post_attention_layernorm": "ffn_norm",
    "mlp.gate_proj": "ffn_gate",
    "mlp.up_proj": "ffn_up",
    "mlp.down_proj": "ffn_down",
}


def permute_qk(w: np.ndarray, n_head: int) -> np.ndarray:
    """transformers' rotate-half row order of a query/key projection -> GGUF's interleaved pairs
    (llama.cpp's convert_hf_to_gguf `permute`); `n_head`: the heads of that projection."""
    return w.reshape(n_head, 2, w.shape[0] // n_head // 2, *w.shape[1:]).swapaxes(1, 2).reshape(w.shape)


def _vocab(tokenizer, n_vocab: int) -> tuple[list[str], list[int], list[str]]:
    """(token strings by id, token types, BPE merges) of a byte-level BPE tokenizer, padded to n_vocab."""
    import gguf

    vocab = tokenizer.get_vocab()
    if len(vocab) > n_vocab:
        raise SamllmError(f"tokenizer has {len(vocab)} tokens, more than the model's {n_vocab} embeddings")
    tokens = [f"[PAD{i}]" for i in range(n_vocab)]
    types = [int(gguf.TokenType.UNUSED)] * n_vocab
    special = set(tokenizer.all_special_ids) | set(getattr(tokenizer, "added_tokens_decoder", {}) or {})
    for tok, i in vocab.items():
        tokens[i] = tok
        types[i] = int(gguf.TokenType.CONTROL if i in special else gguf.TokenType.NORMAL)
    backend = getattr(tokenizer, "backend_tokenizer", None)
    model = json.loads(backend.to_str())["model"] if backend is not None else {}
    if model.get("type") != "BPE":
        raise SamllmError(
            "GGUF export needs a byte-level BPE tokenizer (Llama 3, SmolLM2, GPT-2 kind); "
            f"this one is {model.get('type')!r}"
        )
    merges = [m if isinstance(m, str) else " ".join(m) for m in model.get("merges", [])]
    return tokens, types, merges


def _tensors(model, qtype: str) -> list[tuple[str, np.ndarray, Any]]:
    """(GGUF name, data, GGML type) of every weight; norms stay float32 (llama.cpp needs them so)."""
    import gguf
    import torch

    cfg = model.config
    n_head, n_kv = cfg.num_attention_heads, getattr(cfg, "num_key_value_heads", cfg.num_attention_heads)
    sd = {k: v.detach().to(torch.float32).cpu().numpy() for k, v in model.state_dict().items()}
    base = "model." if any(k.startswith("model.layers.") for k in sd) else ""
    want = gguf.GGMLQuantizationType.Q8_0 if qtype == "q8_0" else gguf.GGMLQuantizationType.F32

    def weight(name: str, w: np.ndarray, matrix: bool):
        if not matrix or want == gguf.GGMLQuantizationType.F32 or w.shape[-1] % 32:
            return name, np.ascontiguousarray(w, dtype=np.float32), gguf.GGMLQuantizationType.F32
        return name, gguf.quants.quantize(np.ascontiguousarray(w, dtype=np.float32), want), want

    out = [weight("token_embd.weight", sd[f"{base}embed_tokens.weight"], True)]
    for i in range(cfg.num_hidden_layers):
        for hf, gg in _LAYER_TENSORS.items():
            key = f"{base}layers.{i}.{hf}.weight"
            if key not in sd:
                raise SamllmError(
                    f"GGUF export: the model has no weight {key} (not a Llama-architecture model)"
                )
            w = sd[key]
            if hf == "self_attn.q_proj":
                w = permute_qk(w, n_head)
            elif hf == "self_attn.k_proj":
                w = permute_qk(w, n_kv)
            out.append(weight(f"blk.{i}.{gg}.weight", w, w.ndim == 2))
    out.append(weight("output_norm.weight", sd[f"{base}norm.weight"], False))
    if not getattr(cfg, "tie_word_embeddings", False):
        out.append(weight("output.weight", sd["lm_head.weight"], True))
    return out


def export_gguf(model, tokenizer, path: Path, qtype: str = "f32") -> Path:
    """Write `model` (a transformers Llama-architecture causal LM, LoRA merged) and `tokenizer`'s vocabulary
    to `path` as GGUF with weight type `qtype` ("f32" or "q8_0"); written to a temporary name and renamed.

    Raises:
        SamllmError: not a Llama-architecture model, a tokenizer that is not byte-level BPE, unknown qtype.
    """
    import gguf

    if qtype not in QTYPES:
        raise SamllmError(f"unknown GGUF weight type {qtype!r}; use one of {', '.join(QTYPES)}")
    cfg = model.config
    kind = getattr(cfg, "model_type", None)
    if kind != "llama":
        raise SamllmError(f"the llama.cpp backend exports Llama-architecture models, not {kind!r}")
    if (
        getattr(cfg, "rope_scaling", None)
        and (cfg.rope_scaling or {}).get("rope_type", "default") != "default"
    ):
        raise SamllmError("GGUF export: RoPE scaling is not supported by this exporter")
    n_vocab = int(cfg.vocab_size)
    tokens, types, merges = _vocab(tokenizer, n_vocab)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    arch = "llama"
    w = gguf.GGUFWriter(str(tmp), arch)
    try:
        w.add_name(str(getattr(cfg, "_name_or_path", "") or "samllm export"))
        w.add_block_count(cfg.num_hidden_layers)
        w.add_context_length(int(getattr(cfg, "max_position_embeddings", 8192)))
        w.add_embedding_length(cfg.hidden_size)
        w.add_feed_forward_length(cfg.intermediate_size)
        w.add_head_count(cfg.num_attention_heads)
        w.add_head_count_kv(getattr(cfg, "num_key_value_heads", cfg.num_attention_heads))
        theta = getattr(cfg, "rope_theta", None)
        if theta is None:
            theta = (getattr(cfg, "rope_parameters", None) or {}).get("rope_theta", 10000.0)
        w.add_rope_freq_base(float(theta))
        w.add_layer_norm_rms_eps(float(cfg.rms_norm_eps))
        w.add_rope_dimension_count(cfg.hidden_size // cfg.num_attention_heads)
        w.add_vocab_size(n_vocab)
        w.add_file_type(gguf.LlamaFileType.MOSTLY_Q8_0 if qtype == "q8_0" else gguf.LlamaFileType.ALL_F32)
        w.add_tokenizer_model("gpt2")
        w.add_tokenizer_pre("default")
        w.add_token_list(tokens)
        w.add_token_types(types)
        w.add_token_merges(merges)
        eos = tokenizer.eos_token_id
        bos = tokenizer.bos_token_id if tokenizer.bos_token_id is not None else eos
        w.add_bos_token_id(int(bos))
        w.add_eos_token_id(int(eos))
        if tokenizer.pad_token_id is not None:
            w.add_pad_token_id(int(tokenizer.pad_token_id))
        w.add_add_bos_token(False)
        for name, data, ggml_type in _tensors(model, qtype):
            w.add_tensor(name, data, raw_dtype=ggml_type)
        w.write_header_to_file()
        w.write_kv_data_to_file()
        w.write_tensors_to_file()
    finally:
        w.close()
    tmp.replace(path)
    return path


#: Bumped when the export changes, so cached GGUF files are rebuilt rather than trusted.
EXPORT_VERSION = 1


def cached_export(loaded, adapter_sha: str, qtype: str) -> Path:
    """The GGUF export of a loaded model (LoRA merged) under samllm's cache folder, written once per base
    model, adapter and weight type (`loaded`: samllm.models.loading.LoadedModel)."""
    import hashlib

    from samllm.models.embedded import cache_root

    key = hashlib.sha256(
        f"{loaded.model_hash}\0{adapter_sha}\0{qtype}\0{EXPORT_VERSION}".encode()
    ).hexdigest()[:24]
    path = cache_root() / "gguf" / f"{key}-{qtype}.gguf"
    if not path.is_file():
        export_gguf(loaded.model, loaded.tokenizer, path, qtype)
    return path
