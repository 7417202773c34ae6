"""The reference decoder of the speed benchmarks and of the decoder tests: transformers' own `generate` with
the same constraint and probes, the decoder samllm used before its own loop (samllm.models.generate). It is
not part of samllm: nothing in the package calls it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from samllm.models.chat import left_padded, pad_eos, render_prompt
from samllm.models.generate import Generation, Timed, generation


def _probe_processor(probe_ids: list[int], store: list):
    import torch
    from transformers import LogitsProcessor

    idx = torch.tensor(probe_ids, dtype=torch.long)

    class _Probe(LogitsProcessor):
        def __call__(self, input_ids, scores):
            store.append(scores[:, idx.to(scores.device)].float().cpu().numpy())
            return scores

    return _Probe()


def _hf_kwargs(
    probe_ids, store: list, constraint, width: int, do_sample, temperature, top_p, seed: int
) -> dict:
    """`model.generate`'s logits processors (probes first, then the constraint) and sampling options; seeds
    torch's generator with `seed` when sampling."""
    import torch

    processors = [_probe_processor(list(probe_ids), store)] if probe_ids else []
    if constraint is not None:
        processors.append(constraint.processor(width))
    kwargs: dict[str, Any] = {"logits_processor": processors} if processors else {}
    if do_sample:
        torch.manual_seed(seed)
        kwargs.update(do_sample=True, temperature=temperature, top_p=top_p, top_k=0)
    else:
        kwargs.update(do_sample=False, temperature=None, top_p=None, top_k=None)
    return kwargs


def generate_hf(
    model,
    tokenizer,
    prompts: Sequence[Sequence[dict]],
    *,
    max_new_tokens: int = 256,
    batch_size: int = 8,
    probe_ids: Sequence[int] = (),
    do_sample: bool = False,
    temperature: float = 0.7,
    top_p: float = 0.95,
    seed: int = 0,
    constraint=None,
) -> list[Generation]:
    """`generate` through transformers' `model.generate` (the decoder samllm used before its own loop):
    kept as the reference the benchmark compares with. No prefix cache, no fast-forward.

    Prompts are sorted by length and batched (left padding) to limit padding; results come back in the
    input order. Greedy by default; `do_sample` draws with `temperature`/`top_p` from a generator seeded
    with `seed` (used for bounded retries of unparsable answers). `constraint` (for example
    `samllm.models.constraints.PointCount`) adds its logits processor after the probes, so probes see the
    model's own logits.
    """
    pad, eos = pad_eos(tokenizer)
    texts = [render_prompt(tokenizer, p) for p in prompts]
    encoded = [tokenizer(t, add_special_tokens=False).input_ids for t in texts]
    order = np.argsort([len(e) for e in encoded], kind="stable")
    device = next(model.parameters()).device
    results: list[Generation | None] = [None] * len(prompts)
    for start in range(0, len(order), max(1, batch_size)):
        rows = order[start : start + batch_size]
        ids, mask = left_padded([encoded[i] for i in rows], pad)
        width = ids.shape[1]
        store: list[np.ndarray] = []
        kwargs = _hf_kwargs(probe_ids, store, constraint, width, do_sample, temperature, top_p, seed + start)
        with Timed() as timed:
            out = model.generate(
                input_ids=ids.to(device),
                attention_mask=mask.to(device),
                max_new_tokens=max_new_tokens,
                eos_token_id=eos,
                pad_token_id=pad,
                use_cache=True,
                **kwargs,
            )
        elapsed = timed.seconds
        gen = out[:, width:].cpu().numpy()
        probes = np.stack(store, axis=1) if store else np.zeros((len(rows), gen.shape[1], 0), np.float32)
        for j, i in enumerate(rows):
            row = gen[j].tolist()
            n = row.index(eos) + 1 if eos in row else len(row)
            token_ids = row[:n]
            results[i] = generation(tokenizer, token_ids, probes[j, :n], elapsed, len(rows), len(encoded[i]))
    return results  # type: ignore[return-value]
