"""Hand-written chat-sample JSONL fixtures for the fine-tuning and LLM-predictor tests.

They do not depend on samllm.prompts, so the engine's tests keep passing while the prompt texts change.
"""

from __future__ import annotations

import json
from pathlib import Path

SYSTEM = "Predict the intention and the 4-second trajectory of the target vehicle."


def chat_row(i: int, intention: int) -> dict:
    vy = (0.0, 0.8, -0.8)[intention]
    answer = f"Thought: vy = {vy * 3.6:.2f} km/h\nFinal Answer:\nIntention: {intention}"
    return {
        "sample_id": f"r1-a{i}-t{i}",
        "recording_id": 1,
        "agent_id": i,
        "t_ins": float(i),
        "intention": intention,
        "format": "sam",
        "messages": [
            {"role": "system", "content": SYSTEM},
            {"role": "user", "content": f"The target moves at vx = 110.00 km/h, vy = {vy * 3.6:.2f} km/h."},
            {"role": "assistant", "content": answer},
        ],
    }


def write_dataset(root: Path, n_train: int = 24, n_val: int = 6, fmt: str = "sam") -> Path:
    """A `samllm dataset`-shaped folder: root/jsonl/<fmt>/{train,val}.jsonl."""
    d = Path(root) / "jsonl" / fmt
    d.mkdir(parents=True, exist_ok=True)
    for split, n in (("train", n_train), ("val", n_val)):
        with open(d / f"{split}.jsonl", "w") as f:
            for i in range(n):
                f.write(json.dumps(chat_row(i, i % 3)) + "\n")
    return Path(root)


def sample_row(i: int, intention: int, vx: float = 30.0, seed: int = 0) -> dict:
    """A samples-table row with known ground truth: keep = straight at constant speed; lane change = the
    default SAM variant with W = ±1.75 m, D = 2.5 s, v0 = ±1.2 m/s (sign + for left), dvx = 0.5 m/s."""
    import numpy as np

    from samllm import sam
    from samllm.samples.slots import SLOT_FIELDS, SLOTS, slot_column

    rng = np.random.default_rng([seed, i])
    vx = vx + float(rng.normal(0, 2.0))
    sign = {0: 0.0, 1: 1.0, 2: -1.0}[intention]
    params = np.array([[1.75 * sign, 2.5, 1.2 * sign, 0.5]]) if intention else None
    gt_t = np.round(np.arange(1, 101) / 25.0, 9)
    if params is not None:
        gx, gy = sam.evaluate(sam.DEFAULT_MODEL, params, gt_t, vx)
        gx, gy = gx[0], gy[0]
        vy = 1.2 * sign
    else:
        gx, gy = vx * gt_t, np.zeros_like(gt_t)
        vy = 0.0
    hist_t = np.round(np.arange(-5, 1) * 0.4, 9)
    row = {
        "sample_id": f"1-{i}-{intention}",
        "recording_id": "1",
        "agent_id": i,
        "t_ins": 10.0 + i,
        "intention": intention,
        "split": "test",
        "class": "car",
        "length": 4.5,
        "width": 1.9,
        "num_lanes": 3,
        "lane_position": "middle",
        "vx": vx,
        "vy": vy,
        "ax": 0.0,
        "ay": 0.0,
        "hist_t": hist_t.tolist(),
        "hist_x": (vx * hist_t).tolist(),
        "hist_y": (vy * hist_t * 0.5).tolist(),
        "gt_t": gt_t.tolist(),
        "gt_x": gx.tolist(),
        "gt_y": gy.tolist(),
        "ans4_x": gx[24::25].tolist(),
        "ans4_y": gy[24::25].tolist(),
        "ans20_x": gx[4::5].tolist(),
        "ans20_y": gy[4::5].tolist(),
    }
    for k, key in enumerate(("W", "D", "v0", "dvx")):
        row[f"sam_{key}"] = None if params is None else float(params[0, k])
    for slot in SLOTS:
        for f in SLOT_FIELDS:
            row[slot_column(slot, f)] = None
    return row


def sample_rows(n: int, seed: int = 0) -> list[dict]:
    return [sample_row(i, i % 3, seed=seed) for i in range(n)]


#: An answer's text up to where its thought decides between keeping and changing the lane (keep_bias tests).
HEAD = "Thought:\n- Notable features: Ahead is free; Driving on the rightmost lane\n- Potential behavior:"


class FromHead:
    """Forces HEAD (the random tiny model writes no grammar of its own), then the grammar under test."""

    def __init__(self, tok, grammar):
        self.ids = tok(HEAD, add_special_tokens=False).input_ids
        self.pieces = grammar.pieces
        self.g = grammar

    def action(self, text: str):
        n = 0
        for i in self.ids:
            if len(text) <= sum(len(self.pieces[j]) for j in self.ids[:n]):
                return "force", i
            n += 1
        return self.g.action(text)
