"""Where a LoRA training step's time goes (issue 22: enough training on 2 CPU cores).

Builds the fine-tuning run exactly as `samllm finetune` does (same data encoding, LoRA model, optimizer,
shared prefix), then times micro-batches of the same training samples, variant by variant in interleaved
rounds (a load change on a shared machine hits every variant alike), and prints per variant the wall and
CPU seconds per sample of the forward pass, the backward pass and the optimizer step, with the ratio to
the default (`samllm finetune`'s settings). The token budget of a sample (shared prefix, prompt tail, answer)
is printed first: a step's cost is linear in it.

Variants:
- default: the shared system prompt run once per micro-batch (`--shared-prefix`, the default), LoRA trained in
  every layer, the given batch size;
- no shared prefix: every row runs its own system prompt;
- batch x2: twice the micro-batch (the prefix shared by more rows);
- top half only: `--frozen-layers` half the layers: the LoRA weights of the lower half kept as they start, so
  the backward pass stops half-way.

    python bench/train_step.py --dataset data/v2/ds-train --format sam_cv \
        --init-adapter adapters/smollm2-135m-sam_ca [--batch-size 4] [--rounds 3] [--threads 2]
"""

from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np


def _timed(fn) -> tuple[float, float]:
    """(wall s, CPU s of this process) of fn()."""
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


def _cpu_kind() -> str:
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from llm_speed import _cpu_kind as kind  # the tables' one spelling of the CPU kind

    return kind()


def _freeze_lower_half(model, n_layers: int, frozen: bool) -> None:
    """`samllm finetune --frozen-layers n_layers/2` when frozen, every LoRA weight trained when not."""
    from samllm.finetune.train import _freeze_lower_layers

    for name, p in model.named_parameters():
        if "lora_" in name:
            p.requires_grad = True
    if frozen:
        _freeze_lower_layers(model, n_layers // 2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=Path, required=True, help="a `samllm dataset` output folder")
    ap.add_argument("--format", default="sam_cv", help="answer format trained")
    ap.add_argument("--init-adapter", type=Path, default=None, help="adapter to start from")
    ap.add_argument("--model", default=None, help="base model (default: the embedded SmolLM2-135M)")
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--rounds", type=int, default=3, help="timed rounds per variant (after one warm-up)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()

    import torch

    from samllm.finetune import data as fdata
    from samllm.finetune.config import FinetuneConfig
    from samllm.finetune.loss import answer_loss
    from samllm.finetune.train import _setup, find_dataset

    torch.set_num_threads(args.threads)
    extra = {"model": args.model} if args.model else {}
    cfg = FinetuneConfig(
        format=args.format,
        init_adapter=str(args.init_adapter) if args.init_adapter else None,
        batch_size=args.batch_size,
        threads=args.threads,
        **extra,
    )
    files = find_dataset(args.dataset, args.format, ("train",))
    with TemporaryDirectory() as tmp:
        r, setup = _setup(cfg, Path(tmp), files, None, {})
        r.log.close()
    n_layers = len(r.model.get_base_model().get_decoder().layers)
    ex = r.train
    total = np.array([len(e.input_ids) for e in ex])
    answer = np.array([len(e.input_ids) - e.n_prompt for e in ex])
    n_pre = len(setup.prefix or [])
    dtype = next(r.model.parameters()).dtype
    print(f"CPU: {_cpu_kind()}; torch threads {torch.get_num_threads()}; dtype {dtype}")
    print(
        f"tokens per sample (median of {len(ex)}): {np.median(total):.0f} = shared prefix {n_pre} "
        f"+ prompt tail {np.median(total) - n_pre - np.median(answer):.0f} + answer {np.median(answer):.0f}"
    )

    def step(batch_size: int, prefix: bool) -> tuple[float, float, float, float, float, float]:
        b = [ex[i % len(ex)] for i in range(batch_size)]
        ids, mask, labels = fdata.collate(b, r.pad_id)
        pre = r.prefix_t if prefix else None
        out: dict = {}

        def fwd() -> None:
            out["loss"], out["n"] = answer_loss(r.model, ids, mask, labels, pre)

        fw = _timed(fwd)
        bw = _timed(lambda: (out["loss"] / out["n"]).backward())
        op = _timed(lambda: (r.opt.step(), r.opt.zero_grad(set_to_none=True)))
        return (*fw, *bw, *op)

    variants = {
        "default": (args.batch_size, True, False),
        "no shared prefix": (args.batch_size, False, False),
        "batch x2": (2 * args.batch_size, True, False),
        "top half only": (args.batch_size, True, True),
    }
    if setup.prefix is None:
        variants.pop("no shared prefix")
    r.model.train()
    runs: dict[str, list] = {k: [] for k in variants}
    for rnd in range(args.rounds + 1):
        for name, (bs, prefix, frozen) in variants.items():
            _freeze_lower_half(r.model, n_layers, frozen)
            t = step(bs, prefix)
            if rnd:  # round 0 warms every variant up
                runs[name].append(np.array(t) / bs)
    _freeze_lower_half(r.model, n_layers, False)
    base = np.median(runs["default"], axis=0)
    print(
        "\n| variant | forward wall / CPU s | backward wall / CPU s | optimizer wall / CPU s "
        "| CPU s per sample | ratio to default |"
    )
    print("|---|---|---|---|---|---|")
    for name, rows in runs.items():
        m = np.median(rows, axis=0)
        cpu = m[1] + m[3] + m[5]
        print(
            f"| {name} | {m[0]:.2f} / {m[1]:.2f} | {m[2]:.2f} / {m[3]:.2f} | {m[4]:.2f} / {m[5]:.2f} | "
            f"{cpu:.2f} | {cpu / (base[1] + base[3] + base[5]):.2f} |"
        )
    print(f"\npeak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
