"""The training loss: answer-only causal-LM negative log-likelihood, optionally over a shared prefix."""

from __future__ import annotations

from samllm.finetune import data as fdata


def answer_loss(model, ids, mask, labels, prefix=None):
    """(sum of token NLL over answer tokens (nats), number of answer tokens).

    The LM head runs on answer positions only (saves its cost on the masked prompt). With `prefix` (a
    (1, P) tensor that starts every row, e.g. the shared system prompt), the prefix goes through the
    model once and its keys/values are repeated over the batch: the same loss and gradients as running
    every full row (the gradient through the repeated prefix sums over the rows), at a fraction of the
    cost when the system prompt is a large share of each sequence.
    """
    import torch
    import torch.nn.functional as F

    inner = model.get_base_model() if hasattr(model, "get_base_model") else model
    decoder = inner.get_decoder()
    if prefix is None:
        hidden = decoder(input_ids=ids, attention_mask=mask).last_hidden_state
        target = labels[:, 1:]
    else:
        n_prefix, width = prefix.shape[1], ids.shape[1]
        out = decoder(input_ids=prefix, use_cache=True)
        cache = out["cache"] if "cache" in out else out.past_key_values  # renamed in transformers 5.x
        cache.batch_repeat_interleave(ids.shape[0])
        pos = torch.arange(n_prefix, width, device=ids.device).unsqueeze(0).expand(ids.shape[0], -1)
        hidden = decoder(
            input_ids=ids[:, n_prefix:], attention_mask=mask, cache=cache, position_ids=pos, use_cache=False
        ).last_hidden_state
        target = labels[:, n_prefix + 1 :]
    keep = target != fdata.IGNORE
    h = hidden[:, :-1][keep]
    logits = inner.get_output_embeddings()(h).float()
    loss = F.cross_entropy(logits, target[keep], reduction="sum")
    return loss, int(keep.sum().item())


def shared_prefix(tokenizer, rows: list[dict], examples: list[fdata.Example]) -> list[int] | None:
    """Token ids of the system turn when every example starts with exactly those ids, else None."""
    if not rows or rows[0]["messages"][0]["role"] != "system":
        return None
    text = tokenizer.apply_chat_template(rows[0]["messages"][:1], tokenize=False)
    ids = tokenizer(text, add_special_tokens=False).input_ids
    n = len(ids)
    if n < 8 or any(e.input_ids[:n] != ids or e.n_prompt <= n for e in examples):
        return None
    return ids


def evaluate_loss(
    model, examples: list[fdata.Example], pad_id: int, batch_size: int, prefix: list[int] | None = None
) -> float | None:
    """Mean answer-token NLL (nats) over `examples` (None when there are none)."""
    import torch

    if not examples:
        return None
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    total, count = 0.0, 0
    with torch.no_grad():
        for i in range(0, len(examples), batch_size):
            ids, mask, labels = fdata.collate(examples[i : i + batch_size], pad_id)
            pre = None if prefix is None else torch.tensor([prefix], device=device)
            loss, n = answer_loss(model, ids.to(device), mask.to(device), labels.to(device), pre)
            total += float(loss)
            count += n
    model.train(was_training)
    return total / max(1, count)
