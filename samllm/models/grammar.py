"""The fixed text of the answer grammar, forced while decoding (and fast-forwarded by samllm.models.generate).

Much of an answer is text the grammar (schemas/answer_grammar.md, samllm.prompts.parse) allows only one way:
`Thought:\\n- Notable features:`, `Final Answer:\\n- Intention: "`, the label that goes with the intention
digit, `- SAM: "W=`, `, D=`, `)]"`, EOS... `AnswerGrammar.action(text)` follows the generated text through
the grammar and, where the next text is fixed, forces its next token; everything else (the thought's words,
the digit, the numbers) is left to the model. The point-count rule of `PointCount` is applied first, so this
is a strict superset of that constraint.

Forcing must not invent a tokenization the model never saw: a literal is forced only up to the last point
where the canonical tokenization of *every* plausible continuation splits there (": " before a word is not
forced, since BPE writes the space with the word; "=" before a number is not forced, since "=-" is one
pre-token). This is checked with the tokenizer itself on examples of what may follow, so it holds for any
byte-level BPE tokenizer, not only SmolLM2's.

Forcing a token is exact for greedy decoding whenever the model would have chosen it anyway (a fine-tuned
model writes its grammar), and the plain and the fast-forwarded decoders force the same tokens, so their
answers are the same.
"""

from __future__ import annotations

import re
from functools import cached_property

from samllm.errors import SamllmError
from samllm.models.constraints import PointCount
from samllm.prompts.formats import get_format
from samllm.prompts.render import INTENTION_LABELS

# Examples of what may follow a literal, by the kind of element after it; a split point must hold for all.
FOLLOW = {
    "line": ("Ahead", "A", "1", "(", "-", "'", "no"),
    "digit": ("0", "1", "2"),
    "number": ("0", "-0", "12", "-3"),
    "eos": ("",),
}
_NUMBER_DONE = re.compile(r"-?\d+\.\d\d")
_NUMBER_PART = re.compile(r"-?\d*(?:\.\d?)?")
_TAIL = 16  # characters of preceding text that decide the first forced token's boundary
# The thought's "Potential behavior" line decides the intention (the digit that follows repeats it): keep-lane
# behaviours and lane-change behaviours (samllm.prompts.cot.potential_behavior) by their first word.
_BEHAVIOR = "\n- Potential behavior:"
KEEP_WORDS = ("Normal", "Following")
CHANGE_WORDS = ("Change", "Irregular")
MAX_KEEP_BIAS = 20.0


class _Reader:
    """A position in an answer's text, moved over the pieces of the grammar (`AnswerGrammar.expected`)."""

    def __init__(self, text: str):
        self.text = text
        self.pos = 0

    def lit(self, s: str):
        """True past the literal `s`; its part still to write where the text ends inside it; else False."""
        rest = self.text[self.pos :]
        if len(rest) < len(s):
            return s[len(rest) :] if s.startswith(rest) else False
        if not rest.startswith(s):
            return False
        self.pos += len(s)
        return True

    def line(self):
        """True past the end of the line; None where the line goes on to the end of the text."""
        i = self.text.find("\n", self.pos)
        if i < 0:
            return None
        self.pos = i + 1
        return True

    def number(self):
        """True past a complete number; None inside one at the end of the text; False if not a number."""
        m = _NUMBER_DONE.match(self.text, self.pos)
        if m:
            self.pos = m.end()
            return True
        m = _NUMBER_PART.match(self.text, self.pos)
        return None if m.end() == len(self.text) else False  # inside a number, or not a number


class AnswerGrammar:
    """Forces the fixed text of answers in format `fmt` (and exactly N_POINTS[fmt] trajectory points).

    `action(text)` has the interface of `PointCount.action`: ("free", None), ("ban", index tensor),
    ("force", token id) or ("bias", (index tensor, value)) for the next token of a row whose generated text
    is `text`.

    `keep_bias` (logits, default 0: off) is added to the first tokens of the keep-lane behaviours where the
    thought's "Potential behavior" line begins, the one place an answer decides between keeping the lane and
    changing it: a prior shift from the training mix's class balance toward the traffic's (positive: fewer
    lane changes predicted). Greedy answers with 0 are exactly those without it.
    """

    def __init__(self, tokenizer, fmt: str, keep_bias: float = 0.0):
        keep_bias = float(keep_bias)
        if not -MAX_KEEP_BIAS <= keep_bias <= MAX_KEEP_BIAS:  # also refuses nan
            raise SamllmError(f"keep_bias must be within +-{MAX_KEEP_BIAS:g} logits, got {keep_bias}")
        self.keep_bias = keep_bias
        self._decision: dict[bool, object] = {}
        self.fmt = fmt
        self.k = get_format(fmt).n_points
        self.points = PointCount(tokenizer, self.k)
        self.pieces = self.points.pieces
        self.eos = tokenizer.eos_token_id
        self.tokenizer = tokenizer
        self._split: dict[tuple[str, str, str], list[int]] = {}

    # -- the grammar ---------------------------------------------------------------------------------------
    def expected(self, text: str) -> tuple[str, str] | None:
        """(literal still to write, kind of what follows it) at the end of `text`, "" + "eos" once the answer
        is complete; None where the next text is the model's (or the text has left the grammar)."""
        rd = _Reader(text)
        steps: list = [
            ("lit", "Thought:\n- Notable features: ", "line"),
            ("line",),
            ("lit", "- Potential behavior: ", "line"),
            ("line",),
            ("lit", 'Final Answer:\n- Intention: "', "digit"),
        ]
        for st in steps:
            r = rd.lit(st[1]) if st[0] == "lit" else rd.line()
            if r is not True:
                return (r, st[2]) if isinstance(r, str) else None
        if rd.pos >= len(text):
            return None  # the intention digit is the model's
        digit = text[rd.pos]
        if digit not in "012":
            return None
        rd.pos += 1
        tail = self._tail(int(digit))
        for i, s in enumerate(tail):
            r = rd.lit(s)
            if r is not True:
                return (r, "eos" if i == len(tail) - 1 else "number") if isinstance(r, str) else None
            if i < len(tail) - 1:
                r = rd.number()
                if r is not True:
                    return None
        return ("", "eos") if rd.pos == len(text) else None

    def _tail(self, intention: int) -> list[str]:
        """The literals after the intention digit; a number goes between each two of them."""
        if get_format(self.fmt).sam and intention in (1, 2):
            tail = [f': {INTENTION_LABELS[intention]}"\n- SAM: "W=', ", D=", ", v0=", ", dvx=", '"']
        else:
            tail = [f': {INTENTION_LABELS[intention]}"\n- Trajectory: "[(']
            for i in range(self.k):
                tail += [",", "), (" if i < self.k - 1 else ')]"']
        return tail

    def forced_tokens(self, before: str, literal: str, follow: str) -> list[int]:
        """Canonical tokens of the longest prefix of `literal` that every example continuation in
        FOLLOW[follow] tokenizes the same way after `before` (the last characters written); [] when none
        does."""
        key = (before, literal, follow)
        if key in self._split:
            return self._split[key]
        enc = self._encode
        head = enc(before)
        whole = {c: enc(before + literal + c) for c in FOLLOW[follow]}
        out: list[int] = []
        for b in range(len(literal), 0, -1):
            mid = enc(literal[:b])
            if all(whole[c] == head + mid + enc(literal[b:] + c) for c in whole):
                out = mid
                break
        self._split[key] = out
        return out

    def _encode(self, s: str) -> list[int]:
        return self.tokenizer(s, add_special_tokens=False).input_ids if s else []

    def decision_tokens(self, spaced: bool):
        """The token ids that begin a keep-lane behaviour right after "- Potential behavior:" (`spaced`: the
        space still to write, which BPE writes with the word; else the space already written), as a long
        tensor. The lane-change behaviours must begin with other tokens."""
        if spaced not in self._decision:
            import torch

            head = self._encode(_BEHAVIOR) if spaced else []

            def first(word: str) -> int:
                ids = self._encode(_BEHAVIOR + " " + word) if spaced else self._encode(word)
                if ids[: len(head)] != head or len(ids) == len(head):
                    raise SamllmError(f"keep_bias: the tokenizer merges {word!r} into the text before it")
                return ids[len(head)]

            keep = sorted({first(w) for w in KEEP_WORDS})
            if {first(w) for w in CHANGE_WORDS} & set(keep):
                raise SamllmError("keep_bias: this tokenizer starts keep and lane-change behaviours alike")
            self._decision[spaced] = torch.tensor(keep, dtype=torch.long)
        return self._decision[spaced]

    @cached_property
    def _space_took_bias(self) -> bool:
        """Whether a lone space token begins a canonical keep path (SmolLM2: " Normal" = " " + "Normal")."""
        ids = self._encode(" ")
        return len(ids) == 1 and ids[0] in self.decision_tokens(True).tolist()

    # -- the constraint --------------------------------------------------------------------------------------
    def action(self, text: str) -> tuple[str, object]:
        """What to do at the next step of a row whose generated text is `text` (see PointCount.action)."""
        kind, arg = self.points.action(text)
        if kind == "force":
            return kind, arg
        if self.keep_bias and kind == "free" and text.count("\n") == 2 and text.startswith("Thought:\n"):
            if text.endswith(_BEHAVIOR):
                return "bias", (self.decision_tokens(True), self.keep_bias)
            # SmolLM2 writes " Normal" as " " + "Normal": its lone space already took the bias (once per
            # answer, as a prior shift); only a space outside the canonical paths leaves the words to bias.
            if text.endswith(_BEHAVIOR + " ") and not self._space_took_bias:
                return "bias", (self.decision_tokens(False), self.keep_bias)
        exp = self.expected(text)
        if exp is not None:
            literal, follow = exp
            if literal == "":
                return "force", self.eos
            toks = self.forced_tokens(("\n" + text)[-_TAIL:], literal, follow)
            if toks and not (kind == "ban" and bool((arg == toks[0]).any())):  # type: ignore[attr-defined]
                return "force", toks[0]
        return kind, arg

    def processor(self, width: int):
        """A transformers LogitsProcessor applying `action` (for `model.generate`-based decoding)."""
        return self.points.processor(width, action=self.action)
