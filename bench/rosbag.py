"""Benchmark: ROS bag -> unified Recording, next to the highD path on the same content.

Content: the synthetic highD recording of `--minutes` minutes at 25 Hz with `--vehicles` vehicles (15 min,
1,000 vehicles: ~400,000 object states), read with the highD converter, written (untimed) as a ROS 2 bag of
autoware_perception_msgs/TrackedObjects (mcap storage) with rosbags' writer. Timed, each in a fresh
subprocess (CPU time user + system and peak RSS from `resource.getrusage(RUSAGE_CHILDREN)`, interpreter
start and imports included): `read_bag` on the bag, `read_recording` on the highD CSVs.
Targets: <= 10 CPU-s and <= 800 MB peak RSS for the bag.

    python bench/rosbag.py [--minutes 15] [--vehicles 1000] [--storage mcap|sqlite3|ros1] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGET_CPU_S = 10.0
TARGET_RSS_MB = 800.0

# Each job reports its own usage (RUSAGE_SELF at its end): CPU user + system, peak RSS (KiB on Linux).
_USAGE = """
import resource
u = resource.getrusage(resource.RUSAGE_SELF)
print(u.ru_utime + u.ru_stime, u.ru_maxrss / 1024)
"""
ROSBAG_JOB = (
    """
import sys
from samllm.converters.rosbag import read_bag
recs = read_bag(sys.argv[1])
print(sum(r.tracks.num_rows for r in recs), sum(r.agents.num_rows for r in recs))
"""
    + _USAGE
)
SETUP_JOB = """
import sys
from pathlib import Path
sys.path.insert(0, "tests")
from rosbag_fixtures import known_recording, write_bag
work, frames, vehicles, bag, storage, msgtype = sys.argv[1:]
rec = known_recording(
    Path(work), num_vehicles=int(vehicles), num_frames=int(frames), seed=7, road_length=500.0
)
if not Path(bag).exists():
    write_bag(rec, Path(bag), storage, msgtype, "map")
print(f"{rec.tracks.num_rows} object states, {rec.agents.num_rows} vehicles")
"""
HIGHD_JOB = (
    """
import sys
from samllm.converters.highd import find_recordings, read_recording
rec = read_recording(find_recordings(sys.argv[1])[0])
print(rec.tracks.num_rows, rec.agents.num_rows)
"""
    + _USAGE
)


def measure(job: str, arg: str) -> tuple[float, float, float, str]:
    """(CPU s, peak RSS MB, wall s, result line) of `python -c job arg` in a fresh subprocess."""
    t = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", job, arg], check=True, capture_output=True, text=True, cwd=ROOT
    )
    wall = time.perf_counter() - t
    result, usage = out.stdout.strip().splitlines()[-2:]
    cpu, rss = (float(v) for v in usage.split())
    return cpu, rss, wall, result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=15.0)
    ap.add_argument("--vehicles", type=int, default=1000)
    ap.add_argument("--storage", default="mcap", choices=["mcap", "sqlite3", "ros1"])
    ap.add_argument("--msgtype", default="autoware", choices=["autoware", "autoware_auto", "derived"])
    ap.add_argument(
        "--workdir", type=Path, default=None, help="keep the generated files here (reused if present)"
    )
    args = ap.parse_args()
    work = args.workdir or Path(tempfile.mkdtemp(prefix="samllm-bench-rosbag-"))
    work.mkdir(parents=True, exist_ok=True)
    frames = int(args.minutes * 60 * 25)
    tag = f"{args.vehicles}v_{frames}f"
    bag = work / (
        f"{tag}_{args.msgtype}.bag" if args.storage == "ros1" else f"{tag}_{args.msgtype}_{args.storage}"
    )
    # The content is made in its own process: Linux keeps a parent's peak RSS at fork in its children's
    # ru_maxrss, so this process must stay small for the children's figures to be their own.
    t = time.perf_counter()
    setup = subprocess.run(
        [
            sys.executable,
            "-c",
            SETUP_JOB,
            str(work / tag),
            str(frames),
            str(args.vehicles),
            str(bag),
            args.storage,
            args.msgtype,
        ],
        check=True,
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    print(f"content: {setup.stdout.strip()}, {frames} frames (setup {time.perf_counter() - t:.0f} s, {bag})")
    prefix = str(work / tag / "highd" / "01")
    cpu, rss, wall, out = measure(ROSBAG_JOB, str(bag))
    hcpu, hrss, hwall, hout = measure(HIGHD_JOB, prefix)
    print(
        f"rosbag ({args.storage}, {args.msgtype}): {cpu:.2f} CPU-s, {rss:.0f} MB peak RSS, {wall:.2f} s wall "
        f"-> rows, agents: {out}"
    )
    print(
        f"highD CSV (same content):   {hcpu:.2f} CPU-s, {hrss:.0f} MB peak RSS, {hwall:.2f} s wall -> {hout}"
    )
    print(f"ratio rosbag / highD: CPU {cpu / hcpu:.2f}x, RSS {rss / max(hrss, 1):.2f}x")
    print(
        f"targets: CPU <= {TARGET_CPU_S:g} s: {'met' if cpu <= TARGET_CPU_S else 'MISSED'}; "
        f"RSS <= {TARGET_RSS_MB:g} MB: {'met' if rss <= TARGET_RSS_MB else 'MISSED'}"
    )


if __name__ == "__main__":
    main()
