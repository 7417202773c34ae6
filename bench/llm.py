"""Benchmark of the LLM predictor against the baselines on held-out simulated recordings.

Prints intention accuracy and lateral RMSE at 4 s per class next to the paper's figures and the
issue's targets, the lane-change lateral RMSE relative to constant velocity on the same samples,
generated tokens and time per sample of SAM-LLM vs LC-LLM 20-point on the same backbone and samples,
batch-1 latency and batched throughput on this CPU, and the training cost recorded in the adapters.

    python bench/llm.py --test-dataset data/llm/ds-test --train-dataset data/llm/ds-train \
        --adapter adapters/smollm2-135m-sam [--lc20-adapter PATH] [--limit N] [--out bench-out/llm]

Every figure is measured in this run (baselines included); nothing is compared with a number from
another machine except the paper's, which are printed as references.

    python bench/llm.py --speed --test-dataset data/varied/ds-heldout [--adapter PATH] [--speed-samples 64]

prints only the decoding speed table (bench/llm_speed.py: plain decoder, each exact optimisation alone, all
together, int8, batch 1, with ratios measured in the same run and the answers compared byte for byte).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

PAPER = {
    "acc_overall": 0.9873,
    "acc": {"keep": 0.9907, "left": 0.9743, "right": 0.9861},
    "lat4": {"keep": 0.208, "left": 0.366, "right": 0.350},
    "ms_sam": 747.3,
    "ms_lc20": 1627.8,
}
TARGETS = {
    "acc_overall": 0.987,
    "acc_class": 0.974,
    "lc_lat4": 0.35,
    "keep_lat4": 0.21,
    "lc_vs_cv": 0.70,
    "tokens_ratio": 0.50,
    "time_ratio": 0.60,
}


def evaluate_file(pred_path: Path, dataset: Path) -> dict:
    from samllm.evaluate.load import from_predictions, load_samples
    from samllm.evaluate.metrics import evaluate

    return evaluate(from_predictions(pred_path, load_samples(dataset)))


def run(name: str, predictor: str, dataset: Path, out: Path, limit: int | None, **opts) -> tuple[dict, dict]:
    from samllm.predictors.run import run_predict

    cpu0 = time.process_time()
    summary = run_predict(dataset, predictor, out / f"{name}.parquet", split="all", limit=limit, **opts)
    summary["cpu_s"] = time.process_time() - cpu0
    return summary, evaluate_file(out / f"{name}.parquet", dataset)


def batch1_latency(adapter: Path, dataset: Path, n: int, threads: int | None) -> dict:
    from samllm.predictors import get_predictor
    from samllm.predictors.run import load_samples

    rows = load_samples(dataset, "all", n)
    p = get_predictor("llm", adapter=adapter, batch_size=1, threads=threads, retries=0)
    t0 = time.perf_counter()
    preds = p.predict(rows)
    wall = time.perf_counter() - t0
    tokens = sum(q.tokens for q in preds)
    return {"samples": len(rows), "ms_per_sample": 1000 * wall / len(rows), "tokens_per_s": tokens / wall}


def reference_tokens(dataset: Path) -> dict:
    """Mean tokens (default model's tokenizer, + EOS) of the reference answers of each format on the test
    samples: what a perfectly trained model of each format would generate."""
    import pyarrow.parquet as pq
    from transformers import AutoTokenizer

    from samllm.models.embedded import ensure_cached

    tok = AutoTokenizer.from_pretrained(str(ensure_cached()[0]))
    table = pq.read_table(dataset / "samples.parquet" if dataset.is_dir() else dataset)
    out = {}
    for fmt in ("sam", "lc4", "lc20"):
        texts = table.column(f"answer_{fmt}").to_pylist()
        out[fmt] = sum(len(tok(t, add_special_tokens=False).input_ids) + 1 for t in texts) / len(texts)
    return out


def subset(dataset: Path, k: int, dest: Path) -> Path:
    """A dataset folder holding only the first k samples of each intention (all splits)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(dataset / "samples.parquet" if dataset.is_dir() else dataset)
    intent = table.column("intention").to_pylist()
    seen = {0: 0, 1: 0, 2: 0}
    keep = []
    for i, c in enumerate(intent):
        if seen[c] < k:
            seen[c] += 1
            keep.append(i)
    dest.mkdir(parents=True, exist_ok=True)
    pq.write_table(table.take(pa.array(keep)), dest / "samples.parquet")
    return dest


def verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("met" if ok else "MISSED")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--test-dataset", type=Path, required=True, help="dataset of held-out recordings (all rows used)"
    )
    ap.add_argument("--train-dataset", type=Path, default=None, help="dataset whose train split fits the mlp")
    ap.add_argument(
        "--train-splits",
        default="train,test",
        help="splits of --train-dataset the mlp is fitted on (the same the adapter was trained on)",
    )
    ap.add_argument(
        "--adapter", type=Path, default=None, help="SAM-LLM adapter (--speed: default the shipped one)"
    )
    ap.add_argument(
        "--lc20-adapter", type=Path, default=None, help="LC-LLM 20-point adapter on the same backbone"
    )
    ap.add_argument("--limit", type=int, default=None, help="first N test samples only")
    ap.add_argument(
        "--max-per-class",
        type=int,
        default=None,
        help="at most K samples of each true intention (first in table order), to bound LLM time",
    )
    ap.add_argument("--speed-limit", type=int, default=48, help="samples of the token/time comparison")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", type=Path, default=Path("bench-out/llm"))
    ap.add_argument("--speed", action="store_true", help="only the decoding speed table (bench/llm_speed.py)")
    ap.add_argument(
        "--speed-samples", type=int, default=64, help="--speed: samples, evenly spaced over the table"
    )
    ap.add_argument(
        "--rounds", type=int, default=1, help="--speed: rounds over all variants (median reported)"
    )
    ap.add_argument("--dtype", default="auto", help="--speed: model dtype of the exact variants")
    ap.add_argument("--batch1", type=int, default=8, help="--speed: samples of the batch-1 latency rows")
    ap.add_argument("--no-int8", action="store_true", help="--speed: skip the int8 rows")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.max_per_class:
        args.test_dataset = subset(args.test_dataset, args.max_per_class, args.out / "testset")
    if args.speed:
        import numpy as np
        from llm_speed import print_speed, speed_table

        from samllm.predictors.run import load_samples

        rows = load_samples(args.test_dataset, "all")
        pick = np.unique(
            np.linspace(0, len(rows) - 1, min(args.speed_samples, len(rows))).round().astype(int)
        )
        res = speed_table(
            args.adapter,
            [rows[i] for i in pick],
            args.out,
            batch_size=args.batch_size,
            rounds=args.rounds,
            threads=args.threads,
            dtype=args.dtype,
            batch1=args.batch1,
            int8=not args.no_int8,
        )
        (args.out / "speed.json").write_text(json.dumps(res, indent=2, default=float))
        print_speed(res)
        return
    if args.adapter is None or args.train_dataset is None:
        ap.error("--adapter and --train-dataset are required (except with --speed)")

    res: dict = {"machine": "see bench/RESULTS.md", "date": time.strftime("%Y-%m-%d"), "runs": {}}
    for name, pred, opts in (("cv", "cv", {}), ("ca", "ca", {}), ("mlp", "mlp", {"seed": 0})):
        if name == "mlp":
            from samllm.predictors.run import load_samples

            opts["train_samples"] = [
                r
                for r in load_samples(args.train_dataset, None)
                if r["split"] in args.train_splits.split(",")
            ]
        res["runs"][name] = run(name, pred, args.test_dataset, args.out, args.limit, **opts)
    res["runs"]["sam-llm"] = run(
        "sam-llm",
        "llm",
        args.test_dataset,
        args.out,
        args.limit,
        adapter=args.adapter,
        batch_size=args.batch_size,
        threads=args.threads,
    )
    if args.lc20_adapter:
        lim = min(args.speed_limit, args.limit or args.speed_limit)
        # one greedy pass each (no sampled retries), so time and tokens measure the answer format itself
        res["runs"]["sam-llm-speedset"] = run(
            "sam-llm-speedset",
            "llm",
            args.test_dataset,
            args.out,
            lim,
            adapter=args.adapter,
            batch_size=args.batch_size,
            threads=args.threads,
            retries=0,
        )
        res["runs"]["lc20-llm"] = run(
            "lc20-llm",
            "llm",
            args.test_dataset,
            args.out,
            lim,
            adapter=args.lc20_adapter,
            batch_size=args.batch_size,
            threads=args.threads,
            retries=0,
        )
    res["reference_tokens"] = reference_tokens(args.test_dataset)
    res["batch1"] = batch1_latency(args.adapter, args.test_dataset, 4, args.threads)
    from samllm.finetune.adapter import read_meta, training_total

    res["training"] = training_total(read_meta(args.adapter))  # all stages of a warm-started adapter
    (args.out / "results.json").write_text(json.dumps(res, indent=2, default=float))
    report(res)


def report(res: dict) -> None:
    runs = res["runs"]
    print(
        f"{'predictor':<12} {'n':>5} {'acc':>7} {'keep':>7} {'left':>7} {'right':>7} {'latK@4':>7} "
        f"{'latL@4':>7} "
        f"{'latR@4':>7} {'lcLat@4':>7} {'parse':>6} {'tok':>6} {'ms/smp':>8} {'smp/min':>8}"
    )
    for name, (summ, ev) in runs.items():
        c = ev["classes"]

        def f(v, d=3):
            return "   -   " if v is None else f"{v:7.{d}f}"

        print(
            f"{name:<12} {ev['samples']:>5} {f(ev['overall_accuracy'], 4)} {f(c['keep']['accuracy'], 4)} "
            f"{f(c['left']['accuracy'], 4)} {f(c['right']['accuracy'], 4)} {f(c['keep']['lat_rmse_at'][-1])} "
            f"{f(c['left']['lat_rmse_at'][-1])} {f(c['right']['lat_rmse_at'][-1])} "
            f"{f(ev['lc_lat_rmse_last'])} "
            f"{summ['parse_rate']:6.3f} {ev['tokens_per_sample']:6.1f} {ev['time_per_sample_ms']:8.1f} "
            f"{summ['samples_per_min'] or 0:8.1f}"
        )
    p = PAPER
    print(
        f"{'paper SAM':<12} {'2766':>5} {p['acc_overall']:7.4f} {p['acc']['keep']:7.4f} "
        f"{p['acc']['left']:7.4f} "
        f"{p['acc']['right']:7.4f} {p['lat4']['keep']:7.3f} {p['lat4']['left']:7.3f} "
        f"{p['lat4']['right']:7.3f}"
    )
    _, sam = runs["sam-llm"]
    _, cv = runs["cv"]
    acc_cls = [sam["classes"][k]["accuracy"] for k in ("keep", "left", "right")]
    print("\ntargets (SAM-LLM):")
    print(
        f"  overall accuracy {sam['overall_accuracy']:.4f} >= {TARGETS['acc_overall']}: "
        f"{verdict(sam['overall_accuracy'] >= TARGETS['acc_overall'])}"
    )
    worst = min((a for a in acc_cls if a is not None), default=None)
    print(
        f"  worst class accuracy {worst} >= {TARGETS['acc_class']}: "
        f"{verdict(None if worst is None else worst >= TARGETS['acc_class'])}"
    )
    lc, kp = sam["lc_lat_rmse_last"], sam["keep_lat_rmse_last"]
    print(
        f"  lane-change lateral RMSE at 4 s {lc} <= {TARGETS['lc_lat4']}: "
        f"{verdict(None if lc is None else lc <= TARGETS['lc_lat4'])}"
    )
    print(
        f"  keep-lane lateral RMSE at 4 s {kp} <= {TARGETS['keep_lat4']}: "
        f"{verdict(None if kp is None else kp <= TARGETS['keep_lat4'])}"
    )
    if lc is not None and cv["lc_lat_rmse_last"]:
        red = 1 - lc / cv["lc_lat_rmse_last"]
        print(
            f"  vs constant velocity ({cv['lc_lat_rmse_last']:.3f} m): {100 * red:.1f}% lower, target >= "
            "70%: "
            f"{verdict(red >= TARGETS['lc_vs_cv'])}"
        )
    if "lc20-llm" in runs:
        s_sum, s_ev = runs["sam-llm-speedset"]
        l_sum, l_ev = runs["lc20-llm"]
        tr = s_ev["tokens_per_sample"] / l_ev["tokens_per_sample"]
        ti = s_ev["time_per_sample_ms"] / l_ev["time_per_sample_ms"]
        print(
            f"  tokens SAM/LC20 {s_ev['tokens_per_sample']:.1f}/{l_ev['tokens_per_sample']:.1f} = {tr:.2f} "
            "<= 0.50: "
            f"{verdict(tr <= TARGETS['tokens_ratio'])}"
        )
        print(
            f"  time SAM/LC20 {s_ev['time_per_sample_ms']:.0f}/{l_ev['time_per_sample_ms']:.0f} ms = "
            f"{ti:.2f} <= 0.60: "
            f"{verdict(ti <= TARGETS['time_ratio'])} (paper 747/1628 ms = 0.46)"
        )
    rt = res["reference_tokens"]
    print(
        f"  reference answers (ground-truth texts, same tokenizer): sam {rt['sam']:.1f}, lc4 "
        f"{rt['lc4']:.1f}, "
        f"lc20 {rt['lc20']:.1f} tokens; sam/lc20 = {rt['sam'] / rt['lc20']:.2f}"
    )
    b1 = res["batch1"]
    print(
        f"\nbatch-1 latency {b1['ms_per_sample']:.0f} ms/sample ({b1['tokens_per_s']:.1f} tok/s); "
        f"batched throughput {runs['sam-llm'][0]['samples_per_min']:.1f} samples/min"
    )
    t = res["training"]
    print(
        f"training of the adapter ({t['stages']} stages): {t['steps']} steps, {t['cpu_hours']:.2f} CPU-h, "
        f"{t['wall_s'] / 3600:.2f} h wall, "
        f"peak RSS {t['peak_rss_mb']:.0f} MB"
    )


if __name__ == "__main__":
    main()
