"""Decoder backends (issue 23): samllm's torch decoder against llama.cpp (float32 and Q8_0 exports) and plain
transformers `generate`, on the same prompts, the same adapter (merged), in one process.

    python bench/llm_backend.py --dataset DS [--samples 32] [--rounds 2] [--threads 2] [--out DIR]

Variants, timed batch by batch and interleaved round by round (a load change on a shared machine hits all
alike), batch 8, greedy:
- "generate (plain transformers)": transformers' `generate`, the point-count constraint only
  (bench/hf_reference.py), float32: the baseline of the speed target;
- "torch float32 (default)": samllm's decoder, every exact optimisation, float32;
- "llama.cpp f32", "llama.cpp q8_0": the llama.cpp backend (`--backend llamacpp --gguf-type ...
  --no-drafts`), and each with the speculative drafts (`--drafts`, the torch decoder's default).
For each: s/sample (median over rounds), ratio to plain generate, answers byte-identical to the torch
decoder's, intentions equal, intention accuracy and lane-change lateral RMSE at 4 s against the truth.
Run it under `ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 SAMLLM_CPU_BF16=emulated` on an AVX-512
machine to measure as on an AVX2-only CPU (llama.cpp's kernels are what its build chose: see --help).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=Path, required=True, help="a `samllm dataset` folder")
    ap.add_argument("--adapter", type=Path, default=None, help="default: the shipped adapter")
    ap.add_argument("--samples", type=int, default=32, help="evenly spaced over the dataset")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--no-hf", action="store_true", help="skip plain transformers generate (slow)")
    ap.add_argument("--out", type=Path, default=Path("bench-out/backend"))
    args = ap.parse_args()

    import numpy as np
    import torch
    from hf_reference import generate_hf
    from llm_speed import _accuracy, _cpu_kind, _loadavg

    from samllm.models.constraints import PointCount
    from samllm.predictors.llm import LLMPredictor
    from samllm.predictors.run import load_samples
    from samllm.prompts import build_prompt_messages

    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = load_samples(args.dataset, "all")
    pick = np.unique(np.linspace(0, len(rows) - 1, min(args.samples, len(rows))).round().astype(int))
    rows = [rows[i] for i in pick]
    kw = dict(adapter=args.adapter, retries=0, batch_size=args.batch_size, threads=args.threads)
    t0 = time.perf_counter()
    torch_p = LLMPredictor(dtype="float32", **kw)
    preds = {"torch float32 (default)": torch_p}
    for q in ("f32", "q8_0"):
        preds[f"llama.cpp {q}"] = LLMPredictor(backend="llamacpp", gguf_type=q, drafts=False, **kw)
        preds[f"llama.cpp {q} + drafts"] = LLMPredictor(backend="llamacpp", gguf_type=q, **kw)
    load_s = time.perf_counter() - t0
    tok = torch_p.loaded.tokenizer
    prompts = [build_prompt_messages(r, torch_p.format, torch_p.prompt_style, torch_p.grid) for r in rows]

    def run(p):
        return lambda: p._generate(
            tok,
            prompts,
            max_new_tokens=p.max_new_tokens,
            batch_size=p.batch_size,
            probe_ids=p.digit_ids,
            constraint=p.constraint,
        )

    variants = {name: run(p) for name, p in preds.items()}
    if not args.no_hf:
        variants = {
            "generate (plain transformers)": lambda: generate_hf(
                torch_p.loaded.model,
                tok,
                prompts,
                batch_size=args.batch_size,
                constraint=PointCount(tok, torch_p.constraint.k),
                max_new_tokens=torch_p.max_new_tokens,
                probe_ids=torch_p.digit_ids,
            ),
            **variants,
        }
    for p in preds.values():  # warm-up: kernel set-up, the prefix cache
        p._generate(
            tok,
            prompts[:2],
            max_new_tokens=p.max_new_tokens,
            batch_size=p.batch_size,
            probe_ids=p.digit_ids,
            constraint=p.constraint,
        )
    res: dict = {
        "samples": len(rows),
        "batch_size": args.batch_size,
        "rounds": args.rounds,
        "threads": args.threads,
        "cpu": _cpu_kind(),
        "load_before": _loadavg(),
        "load_s": load_s,
        "runs": {},
    }
    gens: dict = {}
    for r in range(args.rounds):
        for name, fn in variants.items():
            t = time.perf_counter()
            gens[name] = fn()
            wall = (time.perf_counter() - t) / len(rows)
            res["runs"].setdefault(name, {"wall": []})["wall"].append(wall)
            print(f"  round {r + 1} {name:<32} {wall:7.3f} s/sample", flush=True)
    ref = gens["torch float32 (default)"]
    base = statistics.median(
        res["runs"].get("generate (plain transformers)", res["runs"][next(iter(res["runs"]))])["wall"]
    )
    for name, g in gens.items():
        run_ = res["runs"][name]
        run_["median"] = statistics.median(run_["wall"])
        run_["vs_generate"] = base / run_["median"]
        run_["same_text"] = sum(a.text == b.text for a, b in zip(g, ref, strict=True))
        run_["tokens"] = sum(len(x.token_ids) for x in g) / len(g)
        p = preds.get(name, torch_p)
        try:
            run_.update(_accuracy(p, rows, g, args.out, name.split(" (")[0].replace(" ", "_")))
        except Exception as exc:  # noqa: BLE001 - keep the timings
            run_["accuracy_error"] = repr(exc)
        pi = [x.intention for x in _preds(p, rows, g)]
        ri = [x.intention for x in _preds(torch_p, rows, ref)]
        run_["same_intention"] = sum(a == b for a, b in zip(pi, ri, strict=True))
    res["load_after"] = _loadavg()
    (args.out / "backend.json").write_text(json.dumps(res, indent=2, default=float))
    print(
        f"\n{res['cpu']}\n{len(rows)} samples, batch {args.batch_size}, {args.threads} threads, "
        f"{args.rounds} rounds; load {res['load_before']} -> {res['load_after']}"
    )
    print(
        f"{'variant':<32} {'s/sample':>9} {'x generate':>10} {'same text':>10} {'same int.':>10} "
        f"{'acc':>6} {'LC lat@4':>9}"
    )
    for name, run_ in res["runs"].items():
        acc = run_.get("acc")
        lat = run_.get("lc_lat4")
        print(
            f"{name:<32} {run_['median']:9.3f} {run_['vs_generate']:10.2f} "
            f"{run_['same_text']:>5}/{len(rows):<4} {run_['same_intention']:>5}/{len(rows):<4} "
            f"{acc if acc is None else round(acc, 4)!s:>6} {lat if lat is None else round(lat, 3)!s:>9}"
        )


def _preds(p, rows, gens):
    from llm_speed import _predictions

    return _predictions(p, rows, gens)


if __name__ == "__main__":
    main()
