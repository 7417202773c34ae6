"""Peak memory of LLM decoding (issue 15: "peak memory not above today's"), each decoder in its own process.

bench/llm.py --speed runs every variant in one process, so its peak RSS is that of the hungriest variant plus
what the allocator kept from the others. Here each decoder runs alone in a fresh process on the same held-out
prompts: the previous decoder (transformers' `generate`, batch 8) against samllm's loop with every
optimisation (batch 8 and 16), reporting the process's peak RSS before and after decoding and the ratio to
the previous decoder. Usage (from bench/):

    python llm_memory.py --test-dataset ../data/varied/ds-heldout --samples 32
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _child(dataset: Path, samples: int, variant: str, threads: int) -> None:
    """Decode in this process and print {"before": MB, "peak": MB} as JSON on the last line."""
    sys.path.insert(0, str(ROOT))
    import numpy as np
    import torch
    from hf_reference import generate_hf

    from samllm.models.constraints import PointCount
    from samllm.models.generate import generate
    from samllm.predictors.llm import LLMPredictor
    from samllm.predictors.run import load_samples
    from samllm.prompts import build_prompt_messages

    torch.set_num_threads(threads)
    rows = load_samples(dataset, "all")
    rows = [rows[i] for i in np.linspace(0, len(rows) - 1, min(samples, len(rows))).round().astype(int)]
    p = LLMPredictor(retries=0)
    tok = p.loaded.tokenizer
    prompts = [build_prompt_messages(r, p.format, p.prompt_style, p.grid) for r in rows]
    kw = {"max_new_tokens": p.max_new_tokens, "probe_ids": p.digit_ids}
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if variant == "main":
        generate_hf(
            p.loaded.model, tok, prompts, batch_size=8, constraint=PointCount(tok, p.constraint.k), **kw
        )
    else:
        generate(p.loaded.model, tok, prompts, batch_size=int(variant), constraint=p.constraint, **kw)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"before": before, "peak": peak, "dtype": p.loaded.dtype}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--test-dataset", type=Path, required=True, help="dataset of held-out recordings")
    ap.add_argument("--samples", type=int, default=32, help="samples decoded, evenly spaced over the table")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(args.test_dataset, args.samples, args.child, args.threads)
        return
    rows = {}
    labels = {
        "main": "main (transformers generate), batch 8",
        "8": "all (default), batch 8",
        "16": "all, batch 16",
    }
    for variant in ("main", "8", "16"):
        cmd = [
            sys.executable,
            __file__,
            "--test-dataset",
            str(args.test_dataset),
            "--samples",
            str(args.samples),
        ]
        r = subprocess.run(
            [*cmd, "--threads", str(args.threads), "--child", variant],
            capture_output=True,
            text=True,
            check=False,
        )
        if r.returncode:
            sys.exit(f"{labels[variant]} failed:\n{r.stderr[-3000:]}")
        rows[variant] = json.loads(r.stdout.strip().splitlines()[-1])
    print(
        f"LLM decoding peak memory, {args.samples} held-out samples, {rows['main']['dtype']}, "
        "one process each"
    )
    print(f"{'decoder':<40} {'RSS before MB':>14} {'peak MB':>8} {'x main':>7}")
    main_peak = rows["main"]["peak"]
    for variant, r in rows.items():
        print(f"{labels[variant]:<40} {r['before']:14.0f} {r['peak']:8.0f} {r['peak'] / main_peak:7.2f}")


if __name__ == "__main__":
    main()
