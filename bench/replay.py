"""Benchmark: stream replay of a highD-sized recording with the constant-velocity predictor (issue: replay).

Generates the deterministic highD-sized synthetic recording of bench/convert.py (25,000 frames, 1,100
vehicles), converts it to MCAP, then measures in fresh processes:
  1. `samllm convert --to mcap` (the baseline: writing the log alone),
  2. `samllm replay REC.mcap OUT.mcap --predictor cv --mode stream --every 0.4` (one prediction per visible
     vehicle every 0.4 s, every input channel copied, all prediction channels written).
Target: replay <= 10 CPU-s end to end.
Optionally (--llm ADAPTER_OR_DEFAULT) the LLM predictor's batched throughput vs. batch size 1 on a few
samples of the embedded sample is measured too.

Usage: python bench/replay.py [--workdir DIR] [--repeat N] [--llm] [--llm-samples N]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from convert import best  # noqa: E402  (same child-process measurement as the convert benchmark)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--vehicles", type=int, default=1100)
    ap.add_argument("--frames", type=int, default=25000)
    ap.add_argument("--llm", action="store_true", help="also measure LLM batched vs batch-1 throughput")
    ap.add_argument("--llm-samples", type=int, default=8)
    ns = ap.parse_args()
    work = ns.workdir or Path(tempfile.mkdtemp(prefix="samllm-bench-replay-"))
    from samllm.synthetic import write_synthetic_highd

    prefix = write_synthetic_highd(
        work / "highd",
        recording_id=1,
        num_vehicles=ns.vehicles,
        num_frames=ns.frames,
        lane_change_share=0.11,
        seed=42,
    )
    samllm = [sys.executable, "-m", "samllm.cli.main"]
    subprocess.run(
        [*samllm, "convert", str(prefix), str(work / "conv"), "--to", "mcap"], check=True, capture_output=True
    )
    rec = work / "conv" / "01.mcap"
    base = best([*samllm, "convert", str(prefix), str(work / "conv2"), "--to", "mcap"], ns.repeat)
    out = work / "replay_cv.mcap"
    rep = best(
        [
            *samllm,
            "replay",
            str(rec),
            str(out),
            "--predictor",
            "cv",
            "--mode",
            "stream",
            "--every",
            "0.4",
            "--batch-size",
            "4096",
        ],
        ns.repeat,
    )
    from samllm.info import mcap_channels

    chans = {c["topic"]: c["messages"] for c in mcap_channels(out)}
    with open(out, "rb") as fh:
        from samllm.store.mcap_reader import open_reader

        meta = {m.name: dict(m.metadata) for m in open_reader(fh).iter_metadata()}
    q = json.loads(meta["samllm.replay"]["queries"])
    print(
        f"recording: {ns.vehicles} vehicles, {ns.frames} frames; stream queries {q['queries']}, predictions "
        f"{q['usable']} ({q['with_ground_truth']} with a known future), {chans['/samllm/prediction']} stamps"
    )
    print(f"{'step':<42}{'CPU s':>8}{'wall s':>8}{'peak RSS MB':>13}{'x baseline':>12}")
    for name, r in (("convert --to mcap (baseline)", base), ("replay --predictor cv --mode stream", rep)):
        print(
            f"{name:<42}{r['cpu']:>8.2f}{r['wall']:>8.2f}{r['rss_mb']:>13.0f}{r['cpu'] / base['cpu']:>12.2f}"
        )
    print(
        f"output {out.stat().st_size / 1e6:.1f} MB; target replay <= 10 CPU-s: "
        f"{'met' if rep['cpu'] <= 10 else 'MISSED'}"
    )
    if ns.llm:
        llm_throughput(ns.llm_samples)
    print(
        f"machine: {os.cpu_count()} CPUs; python {sys.version.split()[0]}; date {time.strftime('%Y-%m-%d')}"
    )


def llm_throughput(n: int) -> None:
    """LLM predictor on n samples of the embedded sample: batch size 1 vs. n, samples/min."""
    from samllm import load_recording
    from samllm.predictors import get_predictor
    from samllm.replay.queries import event_queries

    sample = Path(__file__).resolve().parent.parent / "sample"
    recs = sorted(sample.glob("*_tracks.csv*"))
    rec = load_recording(recs[0].parent / recs[0].name.split("_")[0])
    inputs, _, _ = event_queries(rec)
    rows = inputs.slice(0, n).to_pylist()
    pred = get_predictor("llm")
    pred.predict(rows[:1])  # warm-up: model load and first call
    for bs in (1, n):
        t = time.perf_counter()
        for i in range(0, len(rows), bs):
            pred.predict(rows[i : i + bs])
        dt = time.perf_counter() - t
        print(
            f"llm batch size {bs:>3}: {dt / len(rows) * 1000:8.0f} ms/sample, {len(rows) / dt * 60:6.1f} "
            "samples/min"
        )


if __name__ == "__main__":
    main()
