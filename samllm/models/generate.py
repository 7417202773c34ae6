"""Batched greedy (or seeded sampled) generation from chat messages, with left padding and the KV cache.

Besides the text, each generation records the logits of chosen "probe" tokens at every step (for
example the digits 0/1/2 of the intention), so class probabilities can be read at the step where the
model wrote its intention, without keeping the full vocabulary logits of every step.

The decoder is samllm's own loop over the model's forward pass (the same on CPU and CUDA, any dtype), so it
can use eight exact optimisations (`Speedups`, all on by default):
- a shared-prefix KV cache: the system message is the same for every sample of an answer format, so its
  key/values are computed once (`PrefixCache`, per model, system message and dtype) and every batch starts
  from them, prefilling only the rest of each prompt;
- grammar fast-forward: tokens the constraint forces (samllm.models.grammar) are appended without a choice
  and run through the model together, one forward pass for a whole run of fixed text;
- batches of prompts sorted by token length (less left padding), results returned in the input order;
- a KV buffer allocated once per batch (`BufferLayer`) instead of a cache concatenated at every step;
- on the CPU in bfloat16, Linear weights prepacked for oneDNN once (samllm.models.packing);
- grouped-query attention over several new tokens without copying the KV cache (samllm.models.attention);
- speculative decoding: draft tokens looked up in the answers already written (samllm.models.drafts) run
  with a row's next token in one pass, and the model keeps those it chooses itself (`_Batch.verify`);
- finished rows dropped from the batch (`_Batch.compact`) instead of carried along as padding.
With greedy decoding the answers are the same with and without them (tests/models/test_fastgen.py,
tests/models/test_drafts.py); sampled
retries draw each row's token from a generator seeded by (seed, prompt, step), so they do not depend on how
rows were batched either. The code is split by concern: samllm.models.batch (one batch's prefill, chunks,
verification and compaction), samllm.models.kv_cache (the prefix and buffer caches), samllm.models.sampling
(seeded retries), samllm.models.chat (prompt rendering, padding). The previous decoder (transformers'
`generate`), the benchmark's and the tests' reference, lives in bench/hf_reference.py.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import numpy as np

from samllm.models.batch import decode_batch
from samllm.models.chat import pad_eos, render_prompt, token_char_spans  # noqa: F401  (re-exported)
from samllm.models.drafts import NgramDrafts
from samllm.models.kv_cache import PrefixCache
from samllm.models.sampling import row_key
from samllm.models.speedups import PLAIN, Speedups  # noqa: F401  (PLAIN: re-exported, the reference decoder)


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


def _batches(encoded: list[list[int]], prefixes: list, batch_size: int, sort: bool) -> list[list[int]]:
    """Row indices per batch: sorted by (prefix, length) without mixing prefixes, or in input order."""
    n, size = len(encoded), max(1, batch_size)
    if not sort:
        return [list(range(i, min(i + size, n))) for i in range(0, n, size)]
    groups: dict = {}
    for i, p in enumerate(prefixes):
        groups.setdefault(p, []).append(i)
    out = []
    for rows in groups.values():
        rows.sort(key=lambda i: len(encoded[i]))  # stable: equal lengths keep the input order
        out += [rows[i : i + size] for i in range(0, len(rows), size)]
    return out


def _prefixes(tokenizer, prompts, encoded, cache: PrefixCache) -> list[tuple[int, ...] | None]:
    """Each prompt's cached system prefix (its token ids), or None where it has none that can be shared."""
    prefixes: list[tuple[int, ...] | None] = [None] * len(prompts)
    for i, p in enumerate(prompts):
        if p and p[0].get("role") == "system":
            ids = cache.prefix_ids(tokenizer, p[0]["content"])
            # at least one prompt token must follow the prefix: its position gives the first logits
            if ids and len(encoded[i]) > len(ids) and tuple(encoded[i][: len(ids)]) == ids:
                prefixes[i] = ids
    return prefixes


def _pieces(tokenizer, constraint) -> list[str]:
    """Each token's text: the constraint's own table where it has one."""
    pieces = getattr(constraint, "pieces", None)
    if pieces is None:
        pieces = tokenizer.batch_decode([[i] for i in range(len(tokenizer))], skip_special_tokens=True)
    return pieces


class Timed:
    """A block run in torch's inference mode; `seconds`: how long it took (inference mode included)."""

    def __enter__(self) -> Timed:
        import torch

        self.t0 = time.perf_counter()
        self.mode = torch.inference_mode()
        self.mode.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.mode.__exit__(*exc)
        self.seconds = time.perf_counter() - self.t0


def generation(tokenizer, token_ids, probes, elapsed: float, n_rows: int, prompt_tokens: int) -> Generation:
    """One row's result; the batch's time is shared evenly by its rows."""
    return Generation(
        text=tokenizer.decode(token_ids, skip_special_tokens=True),
        token_ids=token_ids,
        probe_logits=probes,
        latency_s=elapsed / n_rows,
        prompt_tokens=prompt_tokens,
    )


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
    speedups: Speedups | None = None,
    prefix_cache: PrefixCache | None = None,
    drafts: NgramDrafts | None = None,
) -> list[Generation]:
    """Generate an answer for each prompt (a list of chat messages: system + user).

    Prompts are batched (left padding inside the part after the shared prefix); results come back in the
    input order. Greedy by default; `do_sample` draws with `temperature`/`top_p` (used for bounded retries
    of unparsable answers), each row from a generator seeded by `seed`, its prompt and the step. `constraint`
    (`samllm.models.grammar.AnswerGrammar` or `samllm.models.constraints.PointCount`) bans or forces tokens
    after the probes have read the model's own logits. `speedups` (default: all on) picks the exact
    optimisations; `prefix_cache` keeps prefix key/values across calls, and `drafts` the answers that the
    speculative drafts are looked up in (default: this call only).
    """
    speed = speedups or Speedups()
    pad, eos = pad_eos(tokenizer)
    encoded = [tokenizer(render_prompt(tokenizer, p), add_special_tokens=False).input_ids for p in prompts]
    cache = prefix_cache if prefix_cache is not None else PrefixCache()
    prefixes = _prefixes(tokenizer, prompts, encoded, cache) if speed.prefix_cache else [None] * len(prompts)
    pieces = _pieces(tokenizer, constraint)
    results: list[Generation | None] = [None] * len(prompts)
    from samllm.models.attention import set_packed_gqa
    from samllm.models.packing import set_packed

    set_packed(model, speed.pack_weights)
    set_packed_gqa(model, speed.packed_gqa)
    if speed.drafts and drafts is None:
        drafts = NgramDrafts()
    for rows in _batches(encoded, prefixes, batch_size, speed.sort_by_length):
        shared = {prefixes[i] for i in rows}
        prefix = shared.pop() if len(shared) == 1 else None  # a batch in input order may mix prefixes
        with Timed() as timed:
            outs = decode_batch(
                model,
                [encoded[i] for i in rows],
                prefix,
                cache.kv(model, prefix) if prefix else None,
                pad=pad,
                eos=eos,
                max_new_tokens=max_new_tokens,
                probe_ids=list(probe_ids),
                constraint=constraint,
                pieces=pieces,
                do_sample=do_sample,
                temperature=temperature,
                top_p=top_p,
                keys=[row_key(seed, encoded[i]) for i in rows],
                fast_forward=speed.fast_forward,
                buffer_cache=speed.buffer_cache,
                drafts=drafts if speed.drafts else None,
                drop_finished=speed.drop_finished,
            )
        for i, (token_ids, probes) in zip(rows, outs, strict=True):
            results[i] = generation(tokenizer, token_ids, probes, timed.seconds, len(rows), len(encoded[i]))
    return results  # type: ignore[return-value]
