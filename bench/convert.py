"""Benchmark: highD conversion cost vs. pandas reading the same tracks file (issue: convert).

Generates a deterministic highD-sized recording (about 25,000 frames, 1,100 vehicles, 400,000 rows) with
samllm.synthetic, then runs, each in a fresh process so peak RSS is its own:
  1. pandas.read_csv of XX_tracks.csv (the floor a user knows),
  2. samllm convert --to parquet,
  3. samllm convert --to mcap,
and prints CPU seconds (user + system of the child), wall seconds, peak RSS, and the ratios to (1).
Targets: parquet <= 2x pandas CPU, mcap <= 6x pandas CPU, peak RSS <= 600 MB.

Usage: python bench/convert.py [--workdir DIR] [--repeat N]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PANDAS = "import sys, pandas as pd; df = pd.read_csv(sys.argv[1]); print(len(df))"


def run_child(args: list[str]) -> dict:
    """Run a command in a child process; its CPU seconds, wall seconds and peak RSS (MB)."""
    code = (
        "import resource, subprocess, sys, time, json\n"
        "t = time.perf_counter(); p = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL)\n"
        "w = time.perf_counter() - t; u = resource.getrusage(resource.RUSAGE_CHILDREN)\n"
        "print(json.dumps({'rc': p.returncode, 'cpu': u.ru_utime + u.ru_stime, 'wall': w, "
        "'rss_mb': u.ru_maxrss / 1024}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=True)
    import json

    res = json.loads(out.stdout.strip().splitlines()[-1])
    if res["rc"] != 0:
        raise SystemExit(f"command failed: {' '.join(args)}")
    return res


def best(args: list[str], repeat: int) -> dict:
    runs = [run_child(args) for _ in range(repeat)]
    return min(runs, key=lambda r: r["cpu"]) | {"rss_mb": max(r["rss_mb"] for r in runs)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--vehicles", type=int, default=1100)
    ap.add_argument("--frames", type=int, default=25000)
    ns = ap.parse_args()
    work = ns.workdir or Path(tempfile.mkdtemp(prefix="samllm-bench-"))
    src = work / "highd"
    from samllm.synthetic import write_synthetic_highd

    t = time.perf_counter()
    prefix = write_synthetic_highd(
        src, recording_id=1, num_vehicles=ns.vehicles, num_frames=ns.frames, lane_change_share=0.11, seed=42
    )
    size = (src / "01_tracks.csv").stat().st_size / 1e6
    rows = sum(1 for _ in open(src / "01_tracks.csv")) - 1
    print(
        f"recording: {rows} rows, {ns.vehicles} vehicles, {ns.frames} frames, tracks.csv {size:.1f} MB "
        f"(generated in {time.perf_counter() - t:.1f} s)"
    )
    samllm = [sys.executable, "-m", "samllm.cli.main"]
    pandas = best([sys.executable, "-c", PANDAS, str(src / "01_tracks.csv")], ns.repeat)
    parquet = best([*samllm, "convert", str(prefix), str(work / "out"), "--to", "parquet"], ns.repeat)
    mcap = best([*samllm, "convert", str(prefix), str(work / "out"), "--to", "mcap"], ns.repeat)
    mcap_size = (work / "out" / "01.mcap").stat().st_size / 1e6
    pq_size = sum(f.stat().st_size for f in (work / "out" / "01").iterdir()) / 1e6
    print(f"{'step':<28}{'CPU s':>8}{'wall s':>8}{'peak RSS MB':>13}{'x pandas CPU':>14}")
    for name, r in (
        ("pandas.read_csv (baseline)", pandas),
        ("samllm convert --to parquet", parquet),
        ("samllm convert --to mcap", mcap),
    ):
        print(
            f"{name:<28}{r['cpu']:>8.2f}{r['wall']:>8.2f}{r['rss_mb']:>13.0f}"
            f"{r['cpu'] / pandas['cpu']:>14.2f}"
        )
    print(f"outputs: parquet folder {pq_size:.1f} MB, mcap {mcap_size:.1f} MB")
    ok_pq = parquet["cpu"] <= 2 * pandas["cpu"]
    ok_mc = mcap["cpu"] <= 6 * pandas["cpu"]
    ok_rss = max(parquet["rss_mb"], mcap["rss_mb"]) <= 600
    print(
        f"targets: parquet <= 2x: {'met' if ok_pq else 'MISSED'}; mcap <= 6x: "
        f"{'met' if ok_mc else 'MISSED'}; "
        f"peak RSS <= 600 MB: {'met' if ok_rss else 'MISSED'}"
    )
    print(
        f"machine: {os.cpu_count()} CPUs; python {sys.version.split()[0]}; date {time.strftime('%Y-%m-%d')}"
    )
    _ = resource


if __name__ == "__main__":
    main()
