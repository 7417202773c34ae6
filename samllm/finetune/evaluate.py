"""Validation by generation: greedy answers on held-out rows, decoded as the llm predictor decodes them."""

from __future__ import annotations

import numpy as np

from samllm.models.constraints import PointCount
from samllm.models.generate import generate


def evaluate_parse(
    model, tokenizer, rows: list[dict], fmt: str, max_new_tokens: int, batch_size: int
) -> dict:
    """Greedy answers on `rows`: share that parse, and intention accuracy where rows carry "intention"."""
    if not rows:
        return {}
    try:
        from samllm.prompts import parse_answer
        from samllm.prompts.formats import get_format
    except ImportError:
        return {"parse_rate": None, "note": "samllm.prompts not available"}
    was_training = model.training
    model.eval()
    tokenizer.padding_side = "left"
    # decoded as the llm predictor decodes (point-count constraint), so the parse rate is the one it will see
    gens = generate(
        model,
        tokenizer,
        [r["messages"][:-1] for r in rows],
        max_new_tokens=max_new_tokens,
        batch_size=batch_size,
        constraint=PointCount(tokenizer, get_format(fmt).n_points),
    )
    model.train(was_training)
    parsed = [parse_answer(g.text, fmt) for g in gens]
    ok = [p.ok for p in parsed]
    labelled = [
        (p.intention, r.get("intention")) for p, r in zip(parsed, rows, strict=True) if "intention" in r
    ]
    out = {
        "parse_rate": float(np.mean(ok)),
        "gen_tokens_mean": float(np.mean([len(g.token_ids) for g in gens])),
    }
    if labelled:
        out["intention_acc"] = float(np.mean([a == b for a, b in labelled]))
    return out
