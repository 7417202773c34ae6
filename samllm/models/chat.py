"""Chat prompts as the model reads them, and the tokenizer facts every decoder needs."""

from __future__ import annotations

from collections.abc import Sequence


def render_prompt(tokenizer, messages: Sequence[dict]) -> str:
    """The chat template of the model applied to system+user messages, ending where the assistant starts."""
    return tokenizer.apply_chat_template(list(messages), add_generation_prompt=True, tokenize=False)


def pad_eos(tokenizer) -> tuple:
    """(pad, eos) token ids; the end-of-sequence token pads when the tokenizer has no pad token."""
    eos = tokenizer.eos_token_id
    return (tokenizer.pad_token_id if tokenizer.pad_token_id is not None else eos), eos


def left_padded(seqs: Sequence[Sequence[int]], pad: int):
    """(ids, real): the sequences left-padded with `pad` to the longest, and 1 where a token is real."""
    import torch

    width = max(len(s) for s in seqs)
    ids = torch.full((len(seqs), width), pad, dtype=torch.long)
    real = torch.zeros((len(seqs), width), dtype=torch.long)
    for j, s in enumerate(seqs):
        ids[j, width - len(s) :] = torch.tensor(s)
        real[j, width - len(s) :] = 1
    return ids, real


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
