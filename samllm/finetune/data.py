"""Training texts: reading the dataset's JSONL chat samples and tokenizing them with the loss mask."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from samllm.errors import SourceError, SourceNotFound

IGNORE = -100


@dataclasses.dataclass
class Example:
    """One tokenized training sequence: prompt (masked) + answer + EOS (learned)."""

    sample_id: str
    input_ids: list[int]
    n_prompt: int

    @property
    def labels(self) -> list[int]:
        return [IGNORE] * self.n_prompt + self.input_ids[self.n_prompt :]


def read_jsonl(path: Path) -> list[dict]:
    """Read chat samples `{"sample_id", ..., "messages": [{"role","content"}...]}`, one per line.

    The last message must be the assistant's answer (the training target).

    Raises:
        SourceError: naming the file, line and field of the first bad line.
    """
    path = Path(path)
    if not path.is_file():
        raise SourceNotFound("JSONL file not found", path)
    rows = []
    with open(path, encoding="utf-8") as f:
        for lineno, line in enumerate(f, start=1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as exc:
                raise SourceError(f"invalid JSON ({exc.msg})", path, lineno) from exc
            msgs = row.get("messages") if isinstance(row, dict) else None
            if not isinstance(msgs, list) or len(msgs) < 2:
                raise SourceError(
                    "needs a 'messages' list of at least 2 chat messages", path, lineno, "messages"
                )
            for m in msgs:
                if (
                    not isinstance(m, dict)
                    or not isinstance(m.get("content"), str)
                    or m.get("role")
                    not in (
                        "system",
                        "user",
                        "assistant",
                    )
                ):
                    raise SourceError(
                        "each message needs a role (system/user/assistant) and a content string",
                        path,
                        lineno,
                        "messages",
                    )
            if msgs[-1]["role"] != "assistant":
                raise SourceError("the last message must be the assistant's answer", path, lineno, "messages")
            row.setdefault("sample_id", f"{path.stem}-{lineno}")
            rows.append(row)
    if not rows:
        raise SourceError("no samples in file", path)
    return rows


def encode(tokenizer, messages: list[dict], max_length: int) -> tuple[list[int], int] | None:
    """Token ids of prompt + answer + EOS and the prompt length, or None when longer than max_length.

    The prompt is the model's chat template over the system+user messages with the generation prompt
    appended, exactly what inference feeds; the answer is the assistant's text followed by EOS, so the
    model learns to stop.
    """
    prompt = tokenizer.apply_chat_template(messages[:-1], add_generation_prompt=True, tokenize=False)
    p_ids = tokenizer(prompt, add_special_tokens=False).input_ids
    a_ids = tokenizer(messages[-1]["content"], add_special_tokens=False).input_ids + [tokenizer.eos_token_id]
    if len(p_ids) + len(a_ids) > max_length:
        return None
    return p_ids + a_ids, len(p_ids)


def encode_all(tokenizer, rows: list[dict], max_length: int) -> tuple[list[Example], int]:
    """Encode every row; returns (examples, number dropped for exceeding max_length)."""
    out, dropped = [], 0
    for row in rows:
        enc = encode(tokenizer, row["messages"], max_length)
        if enc is None:
            dropped += 1
            continue
        out.append(Example(str(row["sample_id"]), enc[0], enc[1]))
    return out, dropped


def batch_order(lengths: np.ndarray, batch_size: int, seed: int, epoch: int) -> list[np.ndarray]:
    """Seeded shuffled batches; within groups of 16 batches samples are sorted by length to cut padding."""
    rng = np.random.default_rng([seed, epoch])
    perm = rng.permutation(len(lengths))
    group = batch_size * 16
    batches: list[np.ndarray] = []
    for g in range(0, len(perm), group):
        chunk = perm[g : g + group]
        chunk = chunk[np.argsort(lengths[chunk], kind="stable")]
        batches.extend(chunk[i : i + batch_size] for i in range(0, len(chunk), batch_size))
    order = rng.permutation(len(batches))
    return [batches[i] for i in order]


def collate(examples: list[Example], pad_id: int):
    """Right-padded tensors (input_ids, attention_mask, labels) for a micro-batch."""
    import torch

    width = max(len(e.input_ids) for e in examples)
    ids = torch.full((len(examples), width), pad_id, dtype=torch.long)
    mask = torch.zeros((len(examples), width), dtype=torch.long)
    labels = torch.full((len(examples), width), IGNORE, dtype=torch.long)
    for j, e in enumerate(examples):
        n = len(e.input_ids)
        ids[j, :n] = torch.tensor(e.input_ids)
        mask[j, :n] = 1
        labels[j, :n] = torch.tensor(e.labels)
    return ids, mask, labels


def files_sha256(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(Path(p).read_bytes())
    return "sha256:" + h.hexdigest()
