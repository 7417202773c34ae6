"""One batch of the decoder (`decode_batch`): prefill after the shared prefix, then steps of chunks (the
chosen token, the tokens the grammar forces, draft tokens) verified against the model's own choices, with
finished rows dropped. samllm.models.generate batches the prompts and calls it."""

from __future__ import annotations

from typing import Any

import numpy as np

from samllm.models.chat import left_padded
from samllm.models.drafts import allowed_draft
from samllm.models.kv_cache import buffer_layer_class, cache_kwarg, device_of, new_cache
from samllm.models.sampling import sample_token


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

        self.model, self.device = model, device_of(model)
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
        ids, real = left_padded(tails, pad)
        width = ids.shape[1]
        # room for the prompt and the answer; chunks padded to the widest row and rejected drafts may need
        # more (the buffer then grows)
        extra = self.max_new_tokens // 2 if self.drafts is not None else 0
        capacity = plen + width + self.max_new_tokens + 32 + extra if buffer_cache else None
        cache = new_cache(self.model, capacity, prefix_kv if plen else None, self.n_rows)
        if plen:
            self.mask = torch.cat([torch.ones((self.n_rows, plen), dtype=torch.long), real], dim=1)
        else:
            self.mask = real
        pos = (plen + real.cumsum(1) - 1).masked_fill(real == 0, 1)
        self.lengths = [plen + len(t) for t in tails]
        self.cache_arg = {cache_kwarg(self.model): cache}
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
        elif kind == "bias":
            scores = scores.clone()
            scores[arg[0]] += arg[1]
        if self.do_sample:
            return sample_token(scores, self.temperature, self.top_p, self.keys[j], len(self.tokens[j]))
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
        return allowed_draft(
            self.drafts, self.tokens[j], self.texts[j], room, self.action, self.pieces, self.eos
        )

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
        layer_cls = buffer_layer_class()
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


def decode_batch(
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
