"""Benchmark: CPU cost of one simulated recording, and its lane-change statistics next to highD's.

Runs `samllm.simulate.simulate` once (default: a 15-minute recording, seed 1) and, as the baseline in the
same run, SUMO alone on the same network and demand (stepping only: no subscriptions, no conversion), so
the ratio is samllm's overhead over the simulator. Then prints `samllm.stats` figures of the recording
beside the reference figures of the notes (shared/reference/simulation.md, highd.md).

    python bench/simulate.py [--minutes 15] [--seed 1] [--skip-baseline]
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path


def cpu() -> float:
    """CPU seconds of this process and its finished children (netconvert)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def sumo_only(cfg, work: Path) -> float:
    from samllm.simulate import demand, network
    from samllm.simulate.sumo_run import _import_libsumo

    libsumo = _import_libsumo()
    net = network.write_network(cfg, work)
    routes, _ = demand.write_routes(cfg, work)
    t0 = cpu()
    libsumo.start(
        [
            "sumo",
            "-n",
            str(net),
            "-r",
            str(routes),
            "--step-length",
            f"{cfg.step_length:.6f}",
            "--lateral-resolution",
            "0.5",
            "--seed",
            str(cfg.seed),
            "--no-step-log",
            "true",
            "--no-warnings",
            "true",
            "--threads",
            "1",
        ]
    )
    for _ in range(int(round(cfg.warmup / cfg.step_length)) + cfg.num_frames):
        libsumo.simulationStep()
    libsumo.close()
    return cpu() - t0


# (label, key path in lane_change_stats, sim reference of the notes, highD reference)
ROWS = [
    ("vehicles in the window", ("vehicles",), "~1,200 / 15 min", "~1,830 / 16.5 min"),
    ("visibility median (s)", ("visibility_s", "median"), "13.3", "13.6"),
    ("lane changes", ("lane_changes", "total"), "~120 / 15 min", ""),
    ("complete lane changes per vehicle", ("complete", "per_vehicle"), "0.060", "0.051"),
    ("duration |v_lat|>0.05 median (s)", ("complete", "duration_s", "median"), "5.4-5.5", ""),
    ("duration p5-p95 (s)", ("complete", "duration_s", ("p5", "p95")), "3.5-9.1", ""),
    ("5-95 % displacement time median (s)", ("complete", "duration_5_95_s", "median"), "4.0", ""),
    ("lateral displacement median (m)", ("complete", "displacement_m", "median"), "3.72", ""),
    ("peak lateral speed median (m/s)", ("complete", "peak_lat_speed_mps", "median"), "0.95", ""),
    ("peak lateral speed p5-p95 (m/s)", ("complete", "peak_lat_speed_mps", ("p5", "p95")), "0.65-1.22", ""),
]


def _get(d: dict, path: tuple) -> str:
    for k in path[:-1]:
        d = d[k]
    last = path[-1]
    if isinstance(last, tuple):
        return "-".join(f"{d[k]:.2f}" for k in last)
    v = d[last]
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=15.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--skip-baseline", action="store_true", help="Do not run SUMO alone (halves the time).")
    args = ap.parse_args(argv)

    from samllm.converters.highd import find_recordings, read_recording
    from samllm.simulate import SimConfig, simulate
    from samllm.stats import format_stats, lane_change_stats

    cfg = SimConfig(minutes=args.minutes, seed=args.seed)
    with tempfile.TemporaryDirectory(prefix="samllm-bench-") as tmp:
        t0, w0 = cpu(), time.perf_counter()
        result = simulate(Path(tmp) / "rec", cfg)
        total, wall = cpu() - t0, time.perf_counter() - w0
        stats = lane_change_stats([read_recording(find_recordings(result.prefix)[0])])
        size = sum(p.stat().st_size for p in result.prefix.parent.glob("01_*"))
        base = None if args.skip_baseline else sumo_only(cfg, Path(tmp))
    print(
        f"samllm simulate, {args.minutes:g}-minute recording (+{cfg.warmup:g} s warm-up), seed {args.seed}:"
    )
    print(
        f"  CPU {total:.1f} s ({total / 60:.2f} CPU-min), wall {wall:.1f} s, {size / 1e6:.1f} MB of CSV, "
        f"{result.num_vehicles} vehicles, {result.collisions} collisions, {result.shared_lane_cuts} "
        "shared-lane cuts"
    )
    print(
        f"  per 15 recorded minutes: {total / args.minutes * 15 / 60:.2f} CPU-min (target 2-3 in the notes)"
    )
    if base is not None:
        print(f"  baseline SUMO alone: CPU {base:.1f} s; samllm / SUMO = {total / base:.2f}x")
    print()
    print(f"{'':38s} {'simulated':>12s} {'notes (SUMO)':>16s} {'highD':>16s}")
    for label, path, ref_sim, ref_highd in ROWS:
        print(f"{label:38s} {_get(stats, path):>12s} {ref_sim:>16s} {ref_highd:>16s}")
    print()
    print(format_stats(stats))
    return 0


if __name__ == "__main__":
    sys.exit(main())
