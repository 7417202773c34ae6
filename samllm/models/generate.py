"""Batched greedy (or seeded sampled) generation from chat messages, with left padding and the KV cache.

Besides the text, each generation records the logits of chosen "probe" tokens at every step (for
example the digits 0/1/2 of the intention), so class probabilities can be read at the step where the
model wrote its intention, without keeping the full vocabulary logits of every step.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import numpy as np


@dataclasses.dataclass
class Generation:
    """One generated answer.

    Attributes:
        text: the decoded answer (special tokens removed).
        token_ids: generated token ids up to and including the first EOS (no padding).
        probe_logits: (len(token_ids), n_probe) float32 logits of the probe tokens at each step.
        latency_s: wall time of the batch divided by the batch size (amortised per sample).
        prompt_tokens: number of prompt tokens.
    """

    text: str
    token_ids: list[int]
    probe_logits: np.ndarray
    latency_s: float
    prompt_tokens: int


def render_prompt(tokenizer, messages: Sequence[dict]) -> str:
    """The chat template of the model applied to system+user messages, ending where the assistant starts."""
    return tokenizer.apply_chat_template(list(messages), add_generation_prompt=True, tokenize=False)


def _probe_processor(probe_ids: list[int], store: list):
    import torch
    from transformers import LogitsProcessor

    idx = torch.tensor(probe_ids, dtype=torch.long)

    class _Probe(LogitsProcessor):
        def __call__(self, input_ids, scores):
            store.append(scores[:, idx.to(scores.device)].float().cpu().numpy())
            return scores

    return _Probe()


def generate(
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
    """Generate an answer for each prompt (a list of chat messages: system + user).

    Prompts are sorted by length and batched (left padding) to limit padding; results come back in the
    input order. Greedy by default; `do_sample` draws with `temperature`/`top_p` from a generator seeded
    with `seed` (used for bounded retries of unparsable answers). `constraint` (for example
    `samllm.models.constraints.PointCount`) adds its logits processor after the probes, so probes see the
    model's own logits.
    """
    import torch

    eos = tokenizer.eos_token_id
    pad = tokenizer.pad_token_id if tokenizer.pad_token_id is not None else eos
    texts = [render_prompt(tokenizer, p) for p in prompts]
    encoded = [tokenizer(t, add_special_tokens=False).input_ids for t in texts]
    order = np.argsort([len(e) for e in encoded], kind="stable")
    device = next(model.parameters()).device
    results: list[Generation | None] = [None] * len(prompts)
    for start in range(0, len(order), max(1, batch_size)):
        rows = order[start : start + batch_size]
        width = max(len(encoded[i]) for i in rows)
        ids = torch.full((len(rows), width), pad, dtype=torch.long)
        mask = torch.zeros((len(rows), width), dtype=torch.long)
        for j, i in enumerate(rows):
            seq = encoded[i]
            ids[j, width - len(seq) :] = torch.tensor(seq)
            mask[j, width - len(seq) :] = 1
        store: list[np.ndarray] = []
        processors = [_probe_processor(list(probe_ids), store)] if probe_ids else []
        if constraint is not None:
            processors.append(constraint.processor(width))
        kwargs = {"logits_processor": processors} if processors else {}
        if do_sample:
            torch.manual_seed(seed + start)
            kwargs.update(do_sample=True, temperature=temperature, top_p=top_p, top_k=0)
        else:
            kwargs.update(do_sample=False, temperature=None, top_p=None, top_k=None)
        t0 = time.perf_counter()
        with torch.inference_mode():
            out = model.generate(
                input_ids=ids.to(device),
                attention_mask=mask.to(device),
                max_new_tokens=max_new_tokens,
                eos_token_id=eos,
                pad_token_id=pad,
                use_cache=True,
                **kwargs,
            )
        elapsed = time.perf_counter() - t0
        gen = out[:, width:].cpu().numpy()
        probes = np.stack(store, axis=1) if store else np.zeros((len(rows), gen.shape[1], 0), np.float32)
        for j, i in enumerate(rows):
            row = gen[j].tolist()
            n = row.index(eos) + 1 if eos in row else len(row)
            token_ids = row[:n]
            results[i] = Generation(
                text=tokenizer.decode(token_ids, skip_special_tokens=True),
                token_ids=token_ids,
                probe_logits=probes[j, :n],
                latency_s=elapsed / len(rows),
                prompt_tokens=len(encoded[i]),
            )
    return results  # type: ignore[return-value]


def token_char_spans(tokenizer, token_ids: Sequence[int]) -> list[tuple[int, int]]:
    """Character span of each generated token in the decoded text (special tokens take no characters)."""
    spans = []
    pos = 0
    special = set(tokenizer.all_special_ids)
    for tid in token_ids:
        piece = "" if tid in special else tokenizer.decode([tid])
        spans.append((pos, pos + len(piece)))
        pos += len(piece)
    return spans
