"""Grammar constraint on generation: the trajectory line of an answer holds exactly K points.

A small model that has learned the answer grammar still miscounts long point lists (a 20-point answer
that runs on to the token budget is the typical failure). This logits processor watches the generated
text of each row and, inside `- Trajectory: "[`, (1) forbids closing the list before the K-th point,
(2) forbids a token that would continue past the K-th point's ")", and (3) once K points are written,
forces `]"` and then EOS. Everything else (numbers, intention, thought) is left to the model, and the
answer is still validated by `samllm.prompts.parse_answer`.

The probes of `samllm.models.generate` read the logits before this processor runs, so class
probabilities are the model's own.
"""

from __future__ import annotations

MARK = '- Trajectory: "['
CLOSE = ']"'


class PointCount:
    """Exactly `k` points on the trajectory line (the format's N_POINTS)."""

    def __init__(self, tokenizer, k: int):
        import torch

        self.k = k
        self.eos = tokenizer.eos_token_id
        n = len(tokenizer)
        # Each token's text on its own (special tokens -> ""): the answer grammar is ASCII, so byte-level
        # pieces concatenate to the decoded text.
        self.pieces = tokenizer.batch_decode([[i] for i in range(n)], skip_special_tokens=True)
        good_close = {
            i
            for i, p in enumerate(self.pieces)
            if ")" in p and CLOSE.startswith(p[p.index(")") + 1 :]) and p.count(")") == 1
        }
        bad_close = {i for i, p in enumerate(self.pieces) if ")" in p} - good_close
        bracket = {i for i, p in enumerate(self.pieces) if "]" in p}
        self.no_early_close = torch.tensor(sorted(bracket), dtype=torch.long)
        # inside the K-th point: ")" may come only with (a prefix of) the closing `]"`
        self.last_point = torch.tensor(sorted(bad_close | (bracket - good_close)), dtype=torch.long)
        self._forced: dict[str, int] = {}
        self.tokenizer = tokenizer

    def _first_token(self, text: str) -> int:
        if text not in self._forced:
            self._forced[text] = self.tokenizer(text, add_special_tokens=False).input_ids[0]
        return self._forced[text]

    def action(self, text: str) -> tuple[str, object]:
        """What to do at the next step of a row whose generated text is `text`:
        ("free", None), ("ban", index tensor) or ("force", token id)."""
        i = text.find(MARK)
        if i < 0:
            return "free", None
        body = text[i + len(MARK) :]
        n_closed = body.count(")")
        kth = _nth(body, ")", self.k) if n_closed >= self.k else len(body)
        if "]" in body[:kth]:
            return "free", None  # closed early by the model itself (parse will say so)
        if n_closed >= self.k:
            after = body[kth + 1 :]
            if after.startswith(CLOSE):
                return ("force", self.eos) if after == CLOSE else ("free", None)
            if not CLOSE.startswith(after):
                return "free", None  # not recoverable by forcing; parse will reject it
            return "force", self._first_token(CLOSE[len(after) :])
        inside_last = n_closed == self.k - 1 and body.rfind("(") > body.rfind(")")
        return "ban", (self.last_point if inside_last else self.no_early_close)

    def processor(self, width: int, action=None):
        """A transformers LogitsProcessor for a batch whose prompts are `width` tokens (left-padded); `action`
        replaces `self.action` (samllm.models.grammar.AnswerGrammar reuses this processor)."""
        import torch
        from transformers import LogitsProcessor

        outer = self
        act = action or self.action

        class _PointCount(LogitsProcessor):
            def __call__(self, input_ids, scores):
                for j in range(input_ids.shape[0]):
                    text = "".join(outer.pieces[t] for t in input_ids[j, width:].tolist())
                    kind, arg = act(text)
                    if kind == "ban":
                        scores[j, arg.to(scores.device)] = -torch.inf
                    elif kind == "bias":
                        scores[j, arg[0].to(scores.device)] += arg[1]
                    elif kind == "force":
                        forced = scores[j, arg].clone()
                        scores[j, :] = -torch.inf
                        scores[j, arg] = torch.where(torch.isfinite(forced), forced, torch.zeros_like(forced))
                return scores

        return _PointCount()


def _nth(s: str, ch: str, n: int) -> int:
    """Index of the n-th (1-based) occurrence of `ch` in `s`."""
    pos = -1
    for _ in range(n):
        pos = s.index(ch, pos + 1)
    return pos
