"""Grouped-query attention over several new tokens without copying the KV cache ("packed GQA").

SmolLM2 (and Llama-2-70B, Llama-3...) has fewer key/value heads than query heads. For a pass of more than one
token with a mask (prefill of a padded batch, samllm's fast-forwarded and speculative chunks), transformers'
SDPA attention repeats every layer's whole key/value cache to the query heads' count (`repeat_kv`) before
calling the kernel: at batch 8 and ~600 cached positions that is ~320 MB copied per pass on SmolLM2-135M,
more than the matrix products cost. Here the query heads that share a key/value head are stacked along the
query axis instead, (batch, kv heads, groups x tokens, dim), and the mask is repeated to match (a few
hundred KB): the same attention, computed on the cache as it is. Everything else (one token, no mask, a
position bias, no grouping) goes to transformers' own SDPA function unchanged.

The numbers agree with the repeated path to float rounding (the kernel blocks the work differently); answers
are compared with the plain decoder in tests/models/test_fastgen.py and bench/llm_speed.py.
"""

from __future__ import annotations

NAME = "samllm_sdpa"


def packed_gqa_sdpa(
    module, query, key, value, attention_mask, dropout: float = 0.0, scaling=None, is_causal=None, **kwargs
):
    """transformers attention function (the signature of `sdpa_attention_forward`): (B, T, H, D) output."""
    import torch
    from transformers.integrations.sdpa_attention import sdpa_attention_forward

    n_rep = getattr(module, "num_key_value_groups", 1)
    b, h, t, d = query.shape
    if (
        n_rep == 1
        or t == 1
        or attention_mask is None
        or attention_mask.dim() != 4
        or attention_mask.shape[1] != 1
        or kwargs.get("position_bias") is not None
        or kwargs.get("softcap") is not None
    ):
        return sdpa_attention_forward(
            module,
            query,
            key,
            value,
            attention_mask,
            dropout=dropout,
            scaling=scaling,
            is_causal=is_causal,
            **kwargs,
        )
    # query head g * n_rep + r reads key/value head g: rows (r, t) of group g, mask row t for each r
    q = query.reshape(b, h // n_rep, n_rep * t, d)
    mask = attention_mask.repeat(1, 1, n_rep, 1)
    out = torch.nn.functional.scaled_dot_product_attention(
        q, key, value, attn_mask=mask, dropout_p=dropout, scale=scaling
    )
    return out.reshape(b, h, t, d).transpose(1, 2).contiguous(), None


def _register() -> None:
    from transformers import AttentionInterface
    from transformers.masking_utils import AttentionMaskInterface, sdpa_mask

    AttentionInterface.register(NAME, packed_gqa_sdpa)
    AttentionMaskInterface.register(NAME, sdpa_mask)  # the same boolean masks as "sdpa"


def set_packed_gqa(model, on: bool) -> bool:
    """Switch `model` (or the model a peft wrapper holds) between packed-GQA and transformers' SDPA attention;
    a model on another attention implementation (eager, flash...) is left alone. True where packed is on."""
    base = model.get_base_model() if hasattr(model, "get_base_model") else model
    current = getattr(base.config, "_attn_implementation", None)
    if current not in ("sdpa", NAME):
        return False
    want = NAME if on else "sdpa"
    if current != want:
        if on:
            _register()
        base.set_attn_implementation(want)
    return on
