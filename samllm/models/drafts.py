"""Draft tokens for speculative decoding, looked up in the answers already written (n-gram lookup).

SAM-LLM's answers repeat themselves: the thought is made of a few dozen phrases ("Ahead is block; Left front
is free; No right lane; ...") and the numbers often repeat within an answer. `NgramDrafts` keeps the token
sequences of the answers of a run (those being written included) and, for a row whose last tokens are a
known n-gram, proposes the tokens that followed its latest occurrence. samllm.models.generate runs the
proposal through the model together with the row's next token and keeps the longest prefix the model itself
would have chosen, so a draft changes how many forward passes an answer costs, never which tokens it gets
(greedy decoding, or sampling seeded per row and step). A wrong draft only costs the width of a pass.

Memory is bounded: finished answers are kept only as counts, and past `max_tokens` indexed tokens the table
starts again from the answers being written.
"""

from __future__ import annotations

from collections.abc import Sequence


class NgramDrafts:
    """Successor counts of n-grams over token sequences, chained into drafts.

    A draft is extended one token at a time: the longest n-gram of (row + draft so far) that was seen gives
    its most frequent successor, kept while that successor followed at least `min_share` of the n-gram's
    occurrences (an ambiguous point, such as the choice between "block" and "free", ends the draft there
    instead of spending the pass's width on a guess).

    Args:
        orders: n-gram lengths tried, longest first (a longer match predicts better).
        max_draft: most tokens proposed at once.
        min_share: the least share of the n-gram's occurrences that its successor must have had.
        max_tokens: most tokens indexed before the table is cleared (bounds memory on endless runs).
    """

    def __init__(
        self,
        orders: Sequence[int] = (4, 3, 2),
        max_draft: int = 8,
        min_share: float = 0.5,
        max_tokens: int = 2_000_000,
    ):
        if not orders or min(orders) < 1:
            raise ValueError(f"n-gram orders must be >= 1, got {tuple(orders)}")
        self.orders = tuple(sorted(set(orders), reverse=True))
        self.max_draft, self.min_share, self.max_tokens = max_draft, min_share, max_tokens
        self._seqs: list[list[int]] = []
        self._seen: list[int] = []  # per sequence: how many of its positions are indexed
        self._table: dict[tuple[int, ...], dict[int, int]] = {}
        self._indexed = 0
        self.proposed = 0  # draft tokens proposed / accepted (for logs and benchmarks)
        self.accepted = 0

    def track(self, tokens: list[int]) -> int:
        """Start indexing the live list `tokens` (a row's answer, appended to as it is written); its id."""
        if self._indexed > self.max_tokens:
            self._seqs, self._seen, self._table, self._indexed = [], [], {}, 0
        self._seqs.append(tokens)
        self._seen.append(0)
        return len(self._seqs) - 1

    def update(self, sid: int) -> None:
        """Count the n-grams of sequence `sid` written since its last update, with their successors."""
        if sid >= len(self._seqs):
            return  # the table was cleared since this row started: it is indexed again from its next answer
        seq, start = self._seqs[sid], self._seen[sid]
        for end in range(start, len(seq) - 1):  # the n-gram ends at `end`; seq[end + 1] follows it
            nxt = seq[end + 1]
            for n in self.orders:
                if end + 1 >= n:
                    succ = self._table.setdefault(tuple(seq[end + 1 - n : end + 1]), {})
                    succ[nxt] = succ.get(nxt, 0) + 1
        self._indexed += max(0, len(seq) - 1 - start)
        self._seen[sid] = max(start, len(seq) - 1)

    def finish(self, sid: int) -> None:
        """Index the rest of sequence `sid` and let go of it (its counts stay in the table)."""
        self.update(sid)
        if sid < len(self._seqs):
            self._seqs[sid], self._seen[sid] = [], 0

    def _next(self, ctx: list[int]) -> int | None:
        for n in self.orders:
            if len(ctx) < n:
                continue
            succ = self._table.get(tuple(ctx[-n:]))
            if succ is None:
                continue  # unseen: a shorter n-gram may know
            best = max(succ, key=succ.__getitem__)
            return best if succ[best] >= self.min_share * sum(succ.values()) else None
        return None

    def propose(self, tokens: Sequence[int], limit: int | None = None) -> list[int]:
        """Up to `limit` (default max_draft) likely next tokens after `tokens`; [] when none is known."""
        limit = self.max_draft if limit is None else min(limit, self.max_draft)
        ctx = list(tokens[-max(self.orders) :])
        out: list[int] = []
        while len(out) < limit:
            t = self._next(ctx)
            if t is None:
                break
            out.append(t)
            ctx = ctx[1:] + [t] if len(ctx) >= max(self.orders) else ctx + [t]
        return out


def allowed_draft(drafts: NgramDrafts, tokens: list[int], text: str, room: int, action, pieces, eos):
    """The draft `drafts` proposes after a row's `tokens` (at most `room`), cut to what the constraint
    allows: (draft tokens, the constraint's action before each). `action(text)` is the constraint's answer
    for a text ("force" replaces the proposed token, a "ban" of it ends the draft); `text` is the row's text
    so far, `pieces` each token's text. Shared by both decoders (samllm.models.batch, samllm.models.llamacpp).
    """
    import numpy as np

    toks: list[int] = []
    actions: list = []
    for t in drafts.propose(tokens, room):
        kind, arg = act = action(text)
        if kind == "force":
            t = int(arg)
        elif kind == "ban" and bool((np.asarray(arg) == t).any()):
            break
        toks.append(t)
        actions.append(act)
        if t == eos:
            break
        text += pieces[t]
    return toks, actions
