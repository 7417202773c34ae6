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
rows were batched either. `generate_hf` is the previous decoder (transformers' `generate`), kept as the
benchmark's reference.
"""

from __future__ import annotations

import dataclasses
import functools
import time
import zlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from samllm.models.drafts import NgramDrafts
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


def render_prompt(tokenizer, messages: Sequence[dict]) -> str:
    """The chat template of the model applied to system+user messages, ending where the assistant starts."""
    return tokenizer.apply_chat_template(list(messages), add_generation_prompt=True, tokenize=False)


class PrefixCache:
    """Key/values of shared prompt prefixes, computed once and reused by every batch (and every call).

    The prefix of a system message is the token run its rendered prompts share whatever the user says (found
    by rendering two different user messages), so it never assumes how the template or the tokenizer splits
    text; a prompt that does not start with it, or has nothing after it, is prefilled whole. Key/values are
    kept per model object (its weights, dtype and device): a different model clears the cache.
    """

    def __init__(self) -> None:
        self._ids: dict[str, tuple[int, ...]] = {}
        self._kv: dict[tuple[int, ...], list] = {}
        self._model_ref = None
        self.computed = 0  # prefixes run through the model (for tests and logs)

    def prefix_ids(self, tokenizer, system: str) -> tuple[int, ...]:
        """Token ids every prompt with this system message starts with."""
        if system not in self._ids:
            a, b = (
                tokenizer(
                    render_prompt(
                        tokenizer, [{"role": "system", "content": system}, {"role": "user", "content": u}]
                    ),
                    add_special_tokens=False,
                ).input_ids
                for u in ("a", "b")
            )
            n = 0
            while n < min(len(a), len(b)) and a[n] == b[n]:
                n += 1
            self._ids[system] = tuple(a[:n])
        return self._ids[system]

    def kv(self, model, ids: tuple[int, ...]) -> list:
        """[(keys, values)] per layer, batch 1, of the prefix `ids` run through `model`."""
        import torch

        if self._model_ref is not model:
            self._kv.clear()
            self._model_ref = model
        if ids not in self._kv:
            from transformers import DynamicCache

            cache = DynamicCache(config=model.config)
            with torch.inference_mode():
                model(
                    input_ids=torch.tensor([list(ids)], device=_device(model)),
                    use_cache=True,
                    logits_to_keep=1,
                    **{_cache_kwarg(model): cache},
                )
            self._kv[ids] = [(layer.keys, layer.values) for layer in cache.layers]  # type: ignore[union-attr]
            self.computed += 1
        return self._kv[ids]


def _device(model):
    return next(model.parameters()).device


def _cache_kwarg(model) -> str:
    """The forward argument taking the KV cache: `cache` in transformers >= 5.2x, `past_key_values` before."""
    import inspect

    base = (
        model.get_base_model() if hasattr(model, "get_base_model") else model
    )  # a peft wrapper passes it on
    return "cache" if "cache" in inspect.signature(base.forward).parameters else "past_key_values"


@functools.cache
def _buffer_layer_class():
    """BufferLayer, defined once on first use (transformers is imported lazily)."""
    from transformers.cache_utils import DynamicLayer

    class BufferLayer(DynamicLayer):
        """A DynamicLayer whose keys/values live in one buffer of `capacity` positions, written in place;
        the attention gets views of its filled part (the same values and shapes as DynamicLayer's
        concatenation)."""

        def __init__(self, capacity: int):
            super().__init__()
            self.capacity = capacity
            self.filled = 0

        def update(self, key_states, value_states, *args, **kwargs):
            import torch

            if not self.is_initialized:
                self.lazy_initialization(key_states, value_states)
                b, h, _, d = key_states.shape
                shape = (b, h, max(self.capacity, key_states.shape[-2]), d)
                self._k = torch.empty(shape, dtype=key_states.dtype, device=key_states.device)
                self._v = torch.empty(shape, dtype=value_states.dtype, device=value_states.device)
            n, t = self.filled, key_states.shape[-2]
            if n + t > self._k.shape[-2]:  # past the planned capacity: grow (not expected; kept correct)
                grow = max(n + t, 2 * self._k.shape[-2]) - self._k.shape[-2]
                pad = (*self._k.shape[:2], grow, self._k.shape[-1])
                self._k = torch.cat([self._k, self._k.new_empty(pad)], dim=-2)
                self._v = torch.cat([self._v, self._v.new_empty(pad)], dim=-2)
            self._k[:, :, n : n + t] = key_states
            self._v[:, :, n : n + t] = value_states
            self.filled = n + t
            self.keys, self.values = self._k[:, :, : n + t], self._v[:, :, : n + t]
            return self.keys, self.values

    return BufferLayer


def _new_cache(model, capacity: int | None, prefix_kv, n_rows: int):
    """A DynamicCache for a batch of `n_rows`, started from `prefix_kv` (batch-1 per-layer key/values) if any;
    with `capacity`, its layers are BufferLayers of that many positions."""
    from transformers import DynamicCache

    if capacity is None:
        if prefix_kv is None:
            return DynamicCache(config=model.config)
        data = [(k.expand(n_rows, -1, -1, -1), v.expand(n_rows, -1, -1, -1)) for k, v in prefix_kv]
        return DynamicCache(ddp_cache_data=data, config=model.config)
    from transformers.cache_utils import DynamicLayer

    cache = DynamicCache(config=model.config)
    layer_cls = _buffer_layer_class()
    if any(type(layer) is not DynamicLayer for layer in cache.layers):
        return _new_cache(model, None, prefix_kv, n_rows)  # sliding-window layers and the like: as they are
    layers = [layer_cls(capacity) for _ in cache.layers]
    for layer, (k, v) in zip(layers, prefix_kv or [], strict=False):
        layer.update(k.expand(n_rows, -1, -1, -1), v.expand(n_rows, -1, -1, -1))
    cache.layers = layers
    return cache


def _row_key(seed: int, ids: Sequence[int]) -> int:
    """A per-row seed from the run's seed and the prompt's tokens (independent of batching)."""
    return (int(seed) * 2_654_435_761 + zlib.crc32(np.asarray(ids, dtype=np.int64).tobytes())) % (2**62)


def _sample(scores, temperature: float, top_p: float, key: int, step: int) -> int:
    """Top-p sampling at `temperature` with a generator seeded by (row key, step)."""
    import torch

    gen = torch.Generator().manual_seed((key * 1_000_003 + step) % (2**62))
    p = torch.softmax(scores.double() / temperature, dim=-1)
    sp, si = torch.sort(p, descending=True)
    cum = torch.cumsum(sp, 0)
    keep = min(int((cum < top_p).sum()) + 1, len(sp))  # the smallest set whose mass reaches top_p
    cum = cum[:keep]
    u = torch.rand((), generator=gen, dtype=torch.float64) * cum[-1]
    return int(si[min(int(torch.searchsorted(cum, u, right=True)), keep - 1)])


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


def _pad_eos(tokenizer) -> tuple:
    """(pad, eos) token ids; the end-of-sequence token pads when the tokenizer has no pad token."""
    eos = tokenizer.eos_token_id
    return (tokenizer.pad_token_id if tokenizer.pad_token_id is not None else eos), eos


def _pieces(tokenizer, constraint) -> list[str]:
    """Each token's text: the constraint's own table where it has one."""
    pieces = getattr(constraint, "pieces", None)
    if pieces is None:
        pieces = tokenizer.batch_decode([[i] for i in range(len(tokenizer))], skip_special_tokens=True)
    return pieces


class _Timed:
    """A block run in torch's inference mode; `seconds`: how long it took (inference mode included)."""

    def __enter__(self) -> _Timed:
        import torch

        self.t0 = time.perf_counter()
        self.mode = torch.inference_mode()
        self.mode.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.mode.__exit__(*exc)
        self.seconds = time.perf_counter() - self.t0


def _generation(tokenizer, token_ids, probes, elapsed: float, n_rows: int, prompt_tokens: int) -> Generation:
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
    pad, eos = _pad_eos(tokenizer)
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
        with _Timed() as timed:
            outs = _decode_batch(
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
                keys=[_row_key(seed, encoded[i]) for i in rows],
                fast_forward=speed.fast_forward,
                buffer_cache=speed.buffer_cache,
                drafts=drafts if speed.drafts else None,
                drop_finished=speed.drop_finished,
            )
        for i, (token_ids, probes) in zip(rows, outs, strict=True):
            results[i] = _generation(tokenizer, token_ids, probes, timed.seconds, len(rows), len(encoded[i]))
    return results  # type: ignore[return-value]


def _left_padded(seqs: Sequence[Sequence[int]], pad: int):
    """(ids, real): the sequences left-padded with `pad` to the longest, and 1 where a token is real."""
    import torch

    width = max(len(s) for s in seqs)
    ids = torch.full((len(seqs), width), pad, dtype=torch.long)
    real = torch.zeros((len(seqs), width), dtype=torch.long)
    for j, s in enumerate(seqs):
        ids[j, width - len(s) :] = torch.tensor(s)
        real[j, width - len(s) :] = 1
    return ids, real


class _Batch:
    """The per-row state of one batch that `_decode_batch` decodes: tokens, probe logits, decoded text,
    whether a row is done, the next position of each row, and the attention mask and KV cache of the batch.

    A step's chunk of a row is [the chosen token][tokens the grammar forces][draft tokens]: the first two are
    the row's (committed), the drafts are kept only as far as the model, run on the chunk, chooses them
    itself (`verify`); the cache positions of the rest are masked out for good."""

    def __init__(
        self,
        model,
        n_rows: int,
        *,
        eos,
        max_new_tokens,
        probe_ids,
        constraint,
        pieces,
        do_sample,
        temperature,
        top_p,
        keys,
        fast_forward,
        drafts=None,
    ) -> None:
        import torch

        self.model, self.device = model, _device(model)
        self.eos, self.max_new_tokens = eos, max_new_tokens
        self.constraint, self.pieces, self.keys, self.fast_forward = constraint, pieces, keys, fast_forward
        self.do_sample, self.temperature, self.top_p = do_sample, temperature, top_p
        self.n_rows, self.n_probe = n_rows, len(probe_ids)
        self.probe_idx = torch.tensor(probe_ids, dtype=torch.long)
        self.tokens: list[list[int]] = [[] for _ in range(n_rows)]
        self.probes: list[list[np.ndarray]] = [[] for _ in range(n_rows)]
        self.texts = [""] * n_rows
        self.done = [False] * n_rows
        self.lengths: list[int] = []  # next position of each row (from the prefill on)
        self.mask: Any = None
        self.cache_arg: dict = {}
        self.drafts = drafts
        self.sids = [drafts.track(t) for t in self.tokens] if drafts is not None else []
        # per row, this step: committed tokens, and the draft tokens with the constraint's action before each
        self.committed = [0] * n_rows
        self.pending: list[tuple[list[int], list]] = [([], []) for _ in range(n_rows)]
        self.lp: Any = None
        self.slots = list(range(n_rows))  # the row each row of the batch's tensors holds (finished ones go)
        self.slot_of = {j: j for j in self.slots}

    def forward(self, step_ids, step_pos, keep: int):
        # the mask covers the whole cache; the queries' place in it comes from the cache's length
        out = self.model(
            input_ids=step_ids.to(self.device),
            attention_mask=self.mask.to(self.device),
            position_ids=step_pos.to(self.device),
            use_cache=True,
            logits_to_keep=keep,
            **self.cache_arg,
        )
        return out.logits

    def prefill(self, seqs, prefix, prefix_kv, *, pad, buffer_cache: bool):
        """Run the prompts (after the shared prefix, whose key/values start the cache): the last logits."""
        import torch

        plen = len(prefix) if prefix else 0
        tails = [s[plen:] for s in seqs]
        ids, real = _left_padded(tails, pad)
        width = ids.shape[1]
        # room for the prompt and the answer; chunks padded to the widest row and rejected drafts may need
        # more (the buffer then grows)
        extra = self.max_new_tokens // 2 if self.drafts is not None else 0
        capacity = plen + width + self.max_new_tokens + 32 + extra if buffer_cache else None
        cache = _new_cache(self.model, capacity, prefix_kv if plen else None, self.n_rows)
        if plen:
            self.mask = torch.cat([torch.ones((self.n_rows, plen), dtype=torch.long), real], dim=1)
        else:
            self.mask = real
        pos = (plen + real.cumsum(1) - 1).masked_fill(real == 0, 1)
        self.lengths = [plen + len(t) for t in tails]
        self.cache_arg = {_cache_kwarg(self.model): cache}
        return self.forward(ids, pos, 1)[:, -1].float().cpu()

    def add(self, j: int, t: int) -> None:
        self.tokens[j].append(t)
        self.texts[j] += self.pieces[t]
        self.done[j] = t == self.eos or len(self.tokens[j]) >= self.max_new_tokens

    def action(self, text: str) -> tuple[str, Any]:
        return self.constraint.action(text) if self.constraint is not None else ("free", None)

    def choose(self, j: int, scores, action=None) -> int:
        """Row j's next token: forced or banned by the constraint (`action`: its answer for the row's text,
        computed here if not given), else greedy or sampled."""
        import torch

        kind, arg = action if action is not None else self.action(self.texts[j])
        if kind == "force":
            return int(arg)
        if kind == "ban":
            scores = scores.clone()
            scores[arg] = -torch.inf
        if self.do_sample:
            return _sample(scores, self.temperature, self.top_p, self.keys[j], len(self.tokens[j]))
        return int(torch.argmax(scores))

    def next_chunks(self, last) -> list[list[int]]:
        """Each row's new tokens of this step: the chosen one, then with fast-forward the forced ones, then
        with drafts the draft tokens (not yet the row's)."""
        chunks: list[list[int]] = [[] for _ in range(self.n_rows)]
        for j in range(self.n_rows):
            self.committed[j], self.pending[j] = 0, ([], [])
            if self.done[j]:
                continue
            if self.n_probe:
                self.probes[j].append(last[j, self.probe_idx].numpy())
            t = self.choose(j, last[j])
            self.add(j, t)
            chunks[j].append(t)
            while self.fast_forward and self.constraint is not None and not self.done[j]:
                kind, arg = self.action(self.texts[j])
                if kind != "force":
                    break
                self.add(j, int(arg))
                chunks[j].append(int(arg))
            self.committed[j] = len(chunks[j])
            if self.drafts is not None and not self.done[j]:
                self.drafts.update(self.sids[j])
                self.pending[j] = self._draft(j)
                chunks[j] += self.pending[j][0]
        return chunks

    def _draft(self, j: int) -> tuple[list[int], list]:
        """Row j's draft tokens that the constraint allows, each with the constraint's action before it."""
        room = self.max_new_tokens - len(self.tokens[j])
        proposal = self.drafts.propose(self.tokens[j], room)
        text, toks, actions = self.texts[j], [], []
        for t in proposal:
            kind, arg = act = self.action(text)
            if kind == "force":
                t = int(arg)
            elif kind == "ban" and bool((arg == t).any()):
                break
            toks.append(t)
            actions.append(act)
            if t == self.eos:
                break
            text += self.pieces[t]
        return toks, actions

    def run_chunks(self, chunks: list[list[int]], width: int, pad) -> list:
        """Run one step's chunks (left-padded to `width`) through the model. Per row, the logits its
        choices are made from: (1 + drafts, vocabulary), from the position of its last committed token on
        (None for a row without a chunk). Reads the probe logits of the forced tokens (and keeps them for
        the drafts)."""
        import torch

        n = len(self.slots)
        step_ids = torch.full((n, width), pad, dtype=torch.long)
        step_real = torch.zeros((n, width), dtype=torch.long)
        step_pos = torch.tensor([[self.lengths[j]] * width for j in self.slots], dtype=torch.long)
        for i, j in enumerate(self.slots):
            c = chunks[j]
            if c:
                step_ids[i, width - len(c) :] = torch.tensor(c)
                step_real[i, width - len(c) :] = 1
                step_pos[i, width - len(c) :] = torch.arange(self.lengths[j], self.lengths[j] + len(c))
                self.lengths[j] += len(c)
        self.mask = torch.cat([self.mask, step_real], dim=1)
        first = [width - len(c) + self.committed[j] - 1 for j, c in enumerate(chunks)]
        # all of a chunk's positions: drafts need their logits, the probes read the forced tokens', and
        # keeping only the last position of a wider chunk made the unpacked bfloat16 decoder 3x slower (6.2
        # vs 2.0 CPU-s/sample); applying the head only where a choice is made did not measurably help
        logits = self.forward(step_ids, step_pos, width if width > 1 else 1)
        if width > 1 and self.n_probe:
            self.lp = logits[:, :, self.probe_idx.to(logits.device)].float().cpu().numpy()
        rows: list = [None] * self.n_rows
        for i, j in enumerate(self.slots):
            c = chunks[j]
            if c:
                rows[j] = logits[i, first[j] :]
            if width > 1 and self.n_probe:
                # probe logits of forced tokens: the output at the position before each of them
                for k in range(1, self.committed[j]):
                    self.probes[j].append(self.lp[i, width - len(c) + k - 1])
        return rows

    def verify(self, rows: list, width: int):
        """Keep each row's draft tokens as far as the model chooses them itself and mask out the rest: the
        logits each row's next token is chosen from, (rows, vocabulary) float32 on the CPU."""
        import torch

        last = None
        for j, lg in enumerate(rows):
            if lg is None:
                continue
            if last is None:
                last = torch.zeros((self.n_rows, lg.shape[-1]), dtype=torch.float32)
            draft, actions = self.pending[j]
            kept = 0
            for i, t in enumerate(draft):
                if self.done[j] or self.choose(j, lg[i].float().cpu(), actions[i]) != t:
                    break
                if self.n_probe:
                    self.probes[j].append(
                        self.lp[self.slot_of[j], width - len(draft) + i - 1]
                    )  # the one before
                self.add(j, t)
                kept += 1
            if self.drafts is not None and draft:
                self.drafts.proposed += len(draft)
                self.drafts.accepted += kept
            rejected = len(draft) - kept
            if rejected:
                self.mask[self.slot_of[j], self.mask.shape[1] - rejected :] = 0
                self.lengths[j] -= rejected
            last[j] = lg[kept].float().cpu()
        return last

    def compact(self) -> None:
        """Drop finished rows from the batch's tensors (cache, mask) once they are a quarter of it: a
        finished row would otherwise be padding in every later pass."""
        import torch

        keep = [i for i, j in enumerate(self.slots) if not self.done[j]]
        if len(self.slots) - len(keep) < max(1, len(self.slots) // 4) or not keep:
            return
        cache = next(iter(self.cache_arg.values()))
        layer_cls = _buffer_layer_class()
        if not all(type(layer) is layer_cls for layer in cache.layers):
            return  # only samllm's own buffer layers are known to hold nothing else per row
        idx = torch.tensor(keep, device=self.device)
        for layer in cache.layers:
            layer._k, layer._v = layer._k.index_select(0, idx), layer._v.index_select(0, idx)
            layer.keys, layer.values = layer._k[:, :, : layer.filled], layer._v[:, :, : layer.filled]
        self.mask = self.mask[idx.cpu()]
        self.slots = [self.slots[i] for i in keep]
        self.slot_of = {j: i for i, j in enumerate(self.slots)}

    def results(self) -> list[tuple[list[int], np.ndarray]]:
        return [
            (
                self.tokens[j],
                np.array(self.probes[j], dtype=np.float32).reshape(len(self.tokens[j]), self.n_probe),
            )
            for j in range(self.n_rows)
        ]


def _decode_batch(
    model,
    seqs,
    prefix,
    prefix_kv,
    *,
    pad,
    buffer_cache=False,
    drop_finished=False,
    **batch_kw,
) -> list[tuple[list[int], np.ndarray]]:
    """Decode one batch: [(token ids, probe logits)] per row.

    Layout of each row in the KV cache: [shared prefix][left padding][rest of the prompt], then per step a
    chunk [padding][new tokens] (one token, or with fast-forward the chosen token and the forced ones after
    it, and with drafts the draft tokens, masked from the next step on where the model did not keep them).
    Padding is masked and position ids count real tokens only, so every row sees exactly the sequence it
    would see alone.
    """
    batch = _Batch(model, len(seqs), **batch_kw)  # eos, budget, probes, constraint, sampling, drafts
    last = batch.prefill(seqs, prefix, prefix_kv, pad=pad, buffer_cache=buffer_cache)
    while True:
        chunks = batch.next_chunks(last)
        width = max(len(c) for c in chunks)
        # run the chunk while a row goes on, or to read the probe logits of tokens forced after a row's
        # last choice
        if all(batch.done) and not (batch.n_probe and width > 1):
            break
        rows = batch.run_chunks(chunks, width, pad)
        last = batch.verify(rows, width)
        if all(batch.done):
            break
        if drop_finished:
            batch.compact()
    if batch.drafts is not None:
        for sid in batch.sids:
            batch.drafts.finish(sid)
    return batch.results()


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
    pad, eos = _pad_eos(tokenizer)
    texts = [render_prompt(tokenizer, p) for p in prompts]
    encoded = [tokenizer(t, add_special_tokens=False).input_ids for t in texts]
    order = np.argsort([len(e) for e in encoded], kind="stable")
    device = next(model.parameters()).device
    results: list[Generation | None] = [None] * len(prompts)
    for start in range(0, len(order), max(1, batch_size)):
        rows = order[start : start + batch_size]
        ids, mask = _left_padded([encoded[i] for i in rows], pad)
        width = ids.shape[1]
        store: list[np.ndarray] = []
        kwargs = _hf_kwargs(probe_ids, store, constraint, width, do_sample, temperature, top_p, seed + start)
        with _Timed() as timed:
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
            results[i] = _generation(tokenizer, token_ids, probes[j, :n], elapsed, len(rows), len(encoded[i]))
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
