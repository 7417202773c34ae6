"""Benchmark: the local engine vs Ray on several highD-sized recordings (issue 16: scale out on Ray).

Writes N deterministic highD-sized synthetic recordings (samllm.synthetic; default 8 x 1,100 vehicles x
25,000 frames, seeds 1..N), then runs, each step in a fresh process (so start-up and peak memory are its own):
  1. convert (highD CSV -> Parquet + MCAP), local engine, then --engine ray --workers W;
  2. stream replay with the constant-velocity predictor (every vehicle every 0.4 s), local vs Ray;
  3. events replay with the shipped LLM adapter of the first 2 recordings (--llm-limit samples each),
     one process vs W Ray Data actors (skip with --skip-llm).
Each step reports wall seconds of the whole child (interpreter, imports, Ray start-up and shutdown included)
and of the work alone, Ray's start-up time, and the peak RSS of each process that ran recordings (the local
process; each Ray worker or actor, as reported by the task itself). Ray's outputs are checked against the
local engine's: convert byte for byte, replays by content without timing fields (tests/engine_helpers.py).

Usage: python bench/scale.py [--recordings 8] [--vehicles 1100] [--frames 25000] [--workers 2]
                             [--llm-limit 4] [--skip-llm] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def child(step: str, engine: str, workers: int, work: Path, llm_limit: int, tag: str = "") -> dict:
    """One measured step in this process (run by the parent with --child)."""
    from samllm.engine import Task, get_engine
    from samllm.engine.base import peak_rss_mb
    from samllm.engine.jobs import convert_one, source_tasks
    from samllm.engine.replay import plan_replays, run_replays

    t0 = time.perf_counter()
    eng = get_engine(engine, workers=workers if engine == "ray" else None)
    startup = time.perf_counter() - t0
    t1 = time.perf_counter()
    if step == "convert":
        out = work / f"conv_{engine}"
        tasks = [
            Task(t.name, (*t.args, out, "both", True, [work / "raw"])) for t in source_tasks(work / "raw")
        ]
        outcomes = eng.map(convert_one, tasks, desc="convert")
    elif step == "replay":
        logs = sorted((work / "conv_local").glob("*.mcap"))
        plan = plan_replays(logs, work / f"replay_{engine}/")
        outcomes = run_replays(eng, plan, "cv", {}, "stream", 0.4, 16, None)
    else:  # llm
        logs = sorted((work / "conv_local").glob("*.mcap"))[:2]
        plan = plan_replays(logs, work / f"llm_{engine}{tag}/")
        outcomes = run_replays(eng, plan, "llm", {}, "events", 0.4, 8, llm_limit)
    work_s = time.perf_counter() - t1
    t2 = time.perf_counter()
    eng.close()
    shutdown = time.perf_counter() - t2
    failed = [f"{o.name}: {o.error}" for o in outcomes if not o.ok]
    rss = [o.peak_rss_mb for o in outcomes if o.peak_rss_mb is not None]
    preds = sum(getattr(o.value, "predictions", 0) for o in outcomes if o.ok)
    return {
        "step": step,
        "engine": engine,
        "workers": eng.workers,
        "startup_s": startup,
        "work_s": work_s,
        "shutdown_s": shutdown,
        "failed": failed,
        "worker_peak_rss_mb": max(rss) if rss else None,
        "driver_peak_rss_mb": peak_rss_mb(),
        "predictions": preds,
    }


def run_child(step: str, engine: str, args: argparse.Namespace, threads: int | None = None) -> dict:
    cmd = [
        sys.executable,
        __file__,
        "--child",
        step,
        "--engine",
        engine,
        "--workers",
        str(args.workers),
        "--workdir",
        str(args.workdir),
        "--llm-limit",
        str(args.llm_limit),
    ]
    env = dict(
        os.environ,
        SAMLLM_PROGRESS_INTERVAL="0",
        RAY_USAGE_STATS_ENABLED="0",
        PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p),
    )
    if threads is not None:
        env["OMP_NUM_THREADS"] = str(threads)  # torch's intra-op threads (Ray sets 1 for actors of <= 1 CPU)
        cmd += ["--tag", f"{threads}t"]
    t = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    if res.returncode != 0:
        raise SystemExit(f"{step} ({engine}) failed:\n{res.stderr[-3000:]}")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    if out["failed"]:
        raise SystemExit(f"{step} ({engine}): recordings failed: {out['failed']}")
    return out | {"wall_s": wall}


def same_replays(a: Path, b: Path, names: list[str]) -> bool:
    sys.path.insert(0, str(ROOT))
    from tests.engine_helpers import mcap_digest

    return all(mcap_digest(a / n) == mcap_digest(b / n) for n in names)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recordings", type=int, default=8)
    ap.add_argument("--vehicles", type=int, default=1100)
    ap.add_argument("--frames", type=int, default=25000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--llm-limit", type=int, default=4, help="LLM samples per recording (2 recordings)")
    ap.add_argument("--skip-llm", action="store_true")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--engine", default="local", help=argparse.SUPPRESS)
    ap.add_argument("--tag", default="", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(
            json.dumps(child(args.child, args.engine, args.workers, args.workdir, args.llm_limit, args.tag))
        )
        return
    if args.workdir is None:
        args.workdir = Path(tempfile.mkdtemp(prefix="samllm-scale-"))
    from samllm.synthetic import write_synthetic_highd
    from tests.engine_helpers import tree_digest

    t = time.perf_counter()
    for rid in range(1, args.recordings + 1):
        write_synthetic_highd(
            args.workdir / "raw",
            recording_id=rid,
            num_vehicles=args.vehicles,
            num_frames=args.frames,
            seed=rid,
        )
    size = sum(p.stat().st_size for p in (args.workdir / "raw").glob("*_tracks.csv")) / 1e6
    print(
        f"{args.recordings} recordings x {args.vehicles} vehicles x {args.frames} frames, tracks CSV "
        f"{size:.0f} MB "
        f"in all (generated in {time.perf_counter() - t:.1f} s); workdir {args.workdir}"
    )
    rows = []
    steps = ["convert", "replay"] + ([] if args.skip_llm else ["llm"])
    for step in steps:
        for engine, threads in [("local", None), ("ray", None)] + ([("local", 1)] if step == "llm" else []):
            r = run_child(step, engine, args, threads) | {"threads": threads}
            rows.append(r)
            (args.workdir / "steps.json").write_text(json.dumps(rows, indent=1))  # kept if a later step fails
            print(f"  {step:8s} {engine:5s} done in {r['wall_s']:.1f} s", flush=True)
    checks = {
        "convert": tree_digest(args.workdir / "conv_local") == tree_digest(args.workdir / "conv_ray"),
        "replay": same_replays(
            args.workdir / "replay_local", args.workdir / "replay_ray", ["01.mcap", "02.mcap"]
        ),
    }
    if not args.skip_llm:
        names = ["01.mcap", "02.mcap"]
        checks["llm (local with its default threads)"] = same_replays(
            args.workdir / "llm_local", args.workdir / "llm_ray", names
        )
        checks["llm (local with 1 thread, as each actor)"] = same_replays(
            args.workdir / "llm_local1t", args.workdir / "llm_ray", names
        )
    print()
    print(
        f"{'step':8s} {'engine':10s} {'wall s':>7s} {'work s':>7s} {'start s':>7s} {'stop s':>7s} "
        f"{'worker peak MB':>14s} {'driver MB':>9s} {'speed-up':>8s}"
    )
    for step in steps:
        loc = next(r for r in rows if r["step"] == step and r["engine"] == "local")
        for r in (x for x in rows if x["step"] == step):
            label = r["engine"] if r["engine"] == "local" else f"ray x{r['workers'] or '?'}"
            label += f" {r['threads']}t" if r["threads"] else ""
            sp = loc["wall_s"] / r["wall_s"]
            print(
                f"{step:8s} {label:10s} {r['wall_s']:7.1f} {r['work_s']:7.1f} {r['startup_s']:7.1f} "
                f"{r['shutdown_s']:7.1f} "
                f"{r['worker_peak_rss_mb'] or 0:14.0f} {r['driver_peak_rss_mb'] or 0:9.0f} {sp:7.2f}x"
            )
    preds = {r["step"]: r["predictions"] for r in rows if r["engine"] == "local"}
    print(f"predictions: replay {preds.get('replay')}, llm {preds.get('llm', '-')}")
    print(
        "identical to the local engine: "
        + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in checks.items())
    )
    print(
        f"machine: {os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.1f} at the end; python "
        f"{platform.python_version()}; date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()
