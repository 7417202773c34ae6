"""The optimisation loop: learning-rate schedule, micro-batch plan, optimizer steps, periodic log, validation
and checkpoints.

A plain torch loop rather than the HF Trainer: it needs few features (gradient accumulation, a warm-up
+ cosine schedule, periodic checkpoints, a JSON-lines log) and keeping them explicit makes the resume
exact (same data order, optimizer and RNG state) and the CPU cost easy to measure.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from samllm.finetune import data as fdata
from samllm.finetune.checkpoint import rss_mb, save_checkpoint
from samllm.finetune.config import FinetuneConfig
from samllm.finetune.evaluate import evaluate_parse
from samllm.finetune.loss import answer_loss, evaluate_loss

LOG_NAME = "train_log.jsonl"


def lr_at(step: int, total: int, cfg: FinetuneConfig) -> float:
    """Learning rate for optimizer step `step` (0-based): linear warm-up, then cosine/linear/constant."""
    warm = cfg.warmup_steps if cfg.warmup_steps is not None else int(round(cfg.warmup_ratio * total))
    if warm > 0 and step < warm:
        return cfg.lr * (step + 1) / warm
    if cfg.schedule == "constant" or total <= warm:
        return cfg.lr
    frac = (step - warm) / max(1, total - warm)
    if cfg.schedule == "linear":
        return cfg.lr * (1.0 - frac)
    return cfg.lr * 0.5 * (1.0 + math.cos(math.pi * frac))


@dataclass
class Plan:
    """Micro-batches (example indices) of the whole run in order, optimizer steps, micro-batches per epoch."""

    micro: list[np.ndarray]
    total: int
    per_epoch: int


def plan_batches(train: list[fdata.Example], cfg: FinetuneConfig) -> Plan:
    """The run's micro-batches: seeded length-bucketed epochs (`fdata.batch_order`), cut at the step count
    (epochs x batches / accumulation, capped by max_steps). A resume recomputes the same plan."""
    lengths = np.array([len(e.input_ids) for e in train])
    per_epoch = math.ceil(len(train) / cfg.batch_size)
    n_micro = int(math.ceil(cfg.epochs * per_epoch))
    total = max(1, n_micro // cfg.grad_accum)
    if cfg.max_steps is not None:
        total = min(total, cfg.max_steps)
    micro: list[np.ndarray] = []
    epoch = 0
    while len(micro) < total * cfg.grad_accum:
        micro.extend(fdata.batch_order(lengths, cfg.batch_size, cfg.seed, epoch))
        epoch += 1
    return Plan(micro[: total * cfg.grad_accum], total, per_epoch)


class Clock:
    """Wall and CPU seconds of the run, counting what earlier stages of a resumed run spent."""

    def __init__(self, wall_before: float = 0.0, cpu_before: float = 0.0) -> None:
        self.wall_before, self.cpu_before = wall_before, cpu_before
        self.t_wall, self.t_cpu = time.perf_counter(), time.process_time()

    def elapsed(self) -> tuple[float, float]:
        """(wall s, CPU s) so far."""
        return (
            self.wall_before + time.perf_counter() - self.t_wall,
            self.cpu_before + time.process_time() - self.t_cpu,
        )


class TrainLog:
    """The JSON-lines training log (`train_log.jsonl`), appended to and flushed line by line."""

    def __init__(self, outdir: Path) -> None:
        self._f = open(Path(outdir) / LOG_NAME, "a", encoding="utf-8")

    def write(self, entry: dict) -> None:
        self._f.write(json.dumps(entry) + "\n")
        self._f.flush()

    def close(self) -> None:
        self._f.close()


@dataclass
class Run:
    """Everything the loop works with: model and optimizer, encoded data, the plan, log and clock."""

    cfg: FinetuneConfig
    outdir: Path
    model: Any
    opt: Any
    params: list
    tokenizer: Any
    pad_id: int
    device: Any
    train: list[fdata.Example]
    val: list[fdata.Example]
    val_rows: list[dict]  # the validation rows answered by generation (eval_generate, evenly spaced)
    plan: Plan
    log: TrainLog
    clock: Clock
    prefix_t: Any = None
    val_prefix: list[int] | None = None
    peak_before: float = 0.0
    max_new_tokens: int = 0
    last_eval: dict = field(default_factory=dict)
    init_sha256: str | None = None  # the warm-start adapter's, kept in checkpoints to check it on a resume
    command: str | None = None  # the command that started the run, kept in checkpoints for the card


def run_eval(r: Run, step: int) -> dict:
    """Validation loss (and, with eval_generate, the parse rate of greedy answers), logged and returned."""
    cfg = r.cfg
    res = {
        "event": "eval",
        "step": step,
        "val_loss": evaluate_loss(r.model, r.val, r.pad_id, cfg.batch_size, r.val_prefix),
    }
    if cfg.eval_generate and r.val_rows:
        res.update(
            evaluate_parse(
                r.model,
                r.tokenizer,
                r.val_rows,
                cfg.format,
                r.max_new_tokens,
                cfg.batch_size,
            )
        )
    res["wall_s"], res["cpu_s"] = r.clock.elapsed()
    r.log.write(res)
    return res


def train_step(r: Run, step: int) -> tuple[float, int, float, float]:
    """One optimizer step over its grad_accum micro-batches, the loss normalised by the step's answer
    tokens. Returns (mean answer-token loss (nats), tokens, learning rate, gradient norm before clipping)."""
    import torch

    cfg = r.cfg
    lr = lr_at(step, r.plan.total, cfg)
    for g in r.opt.param_groups:
        g["lr"] = lr
    batches = r.plan.micro[step * cfg.grad_accum : (step + 1) * cfg.grad_accum]
    n_tok = sum(int((np.array(r.train[i].labels[1:]) != fdata.IGNORE).sum()) for b in batches for i in b)
    loss_sum = 0.0
    for b in batches:
        ids, mask, labels = fdata.collate([r.train[i] for i in b], r.pad_id)
        dev = r.device
        loss, _ = answer_loss(r.model, ids.to(dev), mask.to(dev), labels.to(dev), r.prefix_t)
        (loss / n_tok).backward()
        loss_sum += float(loss.detach())
    gnorm = torch.nn.utils.clip_grad_norm_(r.params, cfg.max_grad_norm)
    r.opt.step()
    r.opt.zero_grad(set_to_none=True)
    return loss_sum / n_tok, n_tok, lr, float(gnorm)


def _checkpoint(r: Run, step: int) -> None:
    w, c = r.clock.elapsed()
    state = {
        "step": step,
        "total_steps": r.plan.total,
        "config": r.cfg.to_dict(),
        "wall_s": w,
        "cpu_s": c,
        "peak_rss_mb": max(r.peak_before, rss_mb()),
        "init_adapter_sha256": r.init_sha256,
        "command": r.command,
    }
    save_checkpoint(r.outdir, step, r.model, r.opt, state, r.cfg.keep_checkpoints)


def train_loop(r: Run, start_step: int, progress: bool) -> float | None:
    """Steps `start_step`..total with the step log every log_every steps, validation every eval_every
    and checkpoints every checkpoint_every steps, then a final validation (kept in `r.last_eval`).
    Returns the last step's training loss."""
    from samllm.progress import is_quiet, progress_bar

    cfg, total = r.cfg, r.plan.total
    eval_every = cfg.eval_every or max(1, r.plan.per_epoch // cfg.grad_accum)
    r.model.train()
    bar = progress_bar(
        f"finetune {cfg.format}",
        total=total,
        unit="step",
        initial=start_step,
        disable=not progress or is_quiet(),
    )
    last_loss = None
    try:
        for step in range(start_step, total):
            last_loss, n_tok, lr, gnorm = train_step(r, step)
            bar.update(1)
            bar.set_postfix(loss=f"{last_loss:.4f}")
            done = step + 1
            if done % cfg.log_every == 0 or done == total:
                w, c = r.clock.elapsed()
                r.log.write(
                    {
                        "event": "step",
                        "step": done,
                        "epoch": done * cfg.grad_accum / r.plan.per_epoch,
                        "loss": last_loss,
                        "lr": lr,
                        "grad_norm": gnorm,
                        "tokens": n_tok,
                        "wall_s": w,
                        "cpu_s": c,
                    }
                )
            if done % eval_every == 0 and done != total:
                r.last_eval = run_eval(r, done)
            if cfg.checkpoint_every and done % cfg.checkpoint_every == 0 and done != total:
                _checkpoint(r, done)
        r.last_eval = run_eval(r, total)
    finally:
        bar.close()
    return last_loss
