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
