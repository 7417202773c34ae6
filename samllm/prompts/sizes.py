"""Output-size figures per answer format: numbers emitted, characters and (given a tokenizer) tokens."""

from __future__ import annotations

import re
from collections.abc import Iterable
from typing import Any

import numpy as np

_NUMBER_RE = re.compile(r"-?\d+\.\d+")


def count_tokens(tokenizer: Any, text: str) -> int:
    """Tokens of `text` for a Hugging Face tokenizer, a `tokenizers.Tokenizer` or a callable text -> ids."""
    if callable(getattr(tokenizer, "encode", None)):
        try:
            enc = tokenizer.encode(text, add_special_tokens=False)
        except TypeError:
            enc = tokenizer.encode(text)
        return len(enc.ids) if hasattr(enc, "ids") else len(enc)
    if callable(tokenizer):
        return len(tokenizer(text))
    raise TypeError("tokenizer must have .encode(text) or be a callable text -> token ids")


def final_answer(text: str) -> str:
    """The part of an answer after 'Final Answer:' (the whole text when there is no such line)."""
    k = text.find("Final Answer:")
    return text if k < 0 else text[k:]


def output_size(text: str, tokenizer: Any = None) -> dict[str, int | None]:
    """Size of one answer: `numbers` (decimal numbers in the final answer, the intention digit excluded),
    `characters` and `tokens` of the final answer and of the whole answer (`*_total`)."""
    fa = final_answer(text)
    return {
        "numbers": len(_NUMBER_RE.findall(fa)),
        "characters": len(fa),
        "characters_total": len(text),
        "tokens": None if tokenizer is None else count_tokens(tokenizer, fa),
        "tokens_total": None if tokenizer is None else count_tokens(tokenizer, text),
    }


def size_report(
    answers: dict[str, Iterable[str]], intentions: Iterable[int], tokenizer: Any = None
) -> dict[str, dict[str, Any]]:
    """Mean output sizes per format, overall and for keep / lane-change samples, and the reduction of
    numbers against the other formats.

    Args:
        answers: format -> answer texts (one per sample, same order as `intentions`).
        intentions: label per sample (0 keep, 1 left, 2 right).
        tokenizer: optional, see `count_tokens`.
    """
    lab = np.asarray(list(intentions))
    out: dict[str, dict[str, Any]] = {}
    for fmt, texts in answers.items():
        sizes = [output_size(t, tokenizer) for t in texts]
        rep: dict[str, Any] = {"samples": len(sizes)}
        for key in ("numbers", "characters", "characters_total", "tokens", "tokens_total"):
            vals = np.array([s[key] for s in sizes if s[key] is not None], dtype=float)
            rep[key] = float(vals.mean()) if len(vals) else None
            for part, sel in (("keep", lab == 0), ("lane_change", lab > 0)):
                pv = np.array([s[key] for s, m in zip(sizes, sel, strict=True) if m and s[key] is not None])
                rep[f"{key}_{part}"] = float(pv.mean()) if len(pv) else None
        out[fmt] = rep
    lc = "numbers_lane_change"
    if "sam" in out:
        for other in ("lc4", "lc20"):
            if other in out and out[other].get(lc) and out["sam"].get(lc) is not None:
                out["sam"][f"lane_change_numbers_saved_vs_{other}"] = 1.0 - out["sam"][lc] / out[other][lc]
    return out
