"""The hostile-input table of issue "Hostile inputs and faults": every CLI command on every input of
tests/hostile/generate.py, each in a fresh process, counted by outcome.

    python -m tests.hostile.report WORKDIR [--samllm-path PATH]

--samllm-path puts another samllm tree first on PYTHONPATH (a folder holding a `samllm` package laid out as
installed: samllm/{cli,converters,schemas,adapters} copied in), to measure an older release on the same
inputs.
Prints JSON: runs, exit0, exit2, other (any other exit code), tracebacks, leftovers (.tmp files), escapes
(a file written outside OUTDIR or an input changed), hangs (over 60 s).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

COMMANDS = {
    "info": lambda i, o: ["info", i],
    "check": lambda i, o: ["info", i, "--check"],
    "convert": lambda i, o: ["convert", i, f"{o}/conv"],
    "dataset": lambda i, o: ["dataset", i, f"{o}/ds"],
    "stats": lambda i, o: ["stats", i],
    "replay": lambda i, o: ["replay", i, f"{o}/r.mcap", "--predictor", "cv", "--limit", "5"],
}


def tree(root: Path) -> dict[str, str]:
    return {
        str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("workdir", type=Path)
    ap.add_argument("--samllm-path", default=None)
    args = ap.parse_args()
    from samllm.converters.highd import find_recordings, read_recording
    from samllm.synthetic import write_synthetic_highd
    from tests.hostile.generate import generate

    work = args.workdir.resolve()
    shutil.rmtree(work, ignore_errors=True)
    prefix = write_synthetic_highd(work / "syn", num_vehicles=40, num_frames=2000, seed=3)
    inputs = work / "in"
    cases = generate(inputs, read_recording(find_recordings(prefix)[0]))
    escapes = [
        work / "out" / "a" / "escaped",
        work / "out" / "a" / "escaped.mcap",
        Path("/tmp/samllm-escaped"),
        Path("/tmp/samllm-escaped.mcap"),
    ]
    env = dict(os.environ, SAMLLM_MAX_DECOMPRESSED_BYTES=str(64 << 20))
    if args.samllm_path:
        env["PYTHONPATH"] = args.samllm_path
    res = dict.fromkeys(("runs", "exit0", "exit2", "other", "tracebacks", "leftovers", "escapes", "hangs"), 0)
    for inp in cases.values():
        for cmd in COMMANDS.values():
            out = work / "out" / "a" / "b"
            shutil.rmtree(work / "out", ignore_errors=True)
            out.mkdir(parents=True)
            for e in escapes:
                shutil.rmtree(e, ignore_errors=True) if e.is_dir() else e.unlink(missing_ok=True)
            before = tree(inputs)
            res["runs"] += 1
            try:
                r = subprocess.run(
                    [
                        sys.executable,
                        "-c",
                        "from samllm.cli.main import main; main()",
                        *cmd(str(inp), str(out)),
                    ],
                    capture_output=True,
                    text=True,
                    env=env,
                    timeout=60,
                    cwd=work,
                )
            except subprocess.TimeoutExpired:
                res["hangs"] += 1
                continue
            res["exit0" if r.returncode == 0 else "exit2" if r.returncode == 2 else "other"] += 1
            res["tracebacks"] += "Traceback" in r.stderr
            res["leftovers"] += bool(list((work / "out").rglob(".*.tmp")) or list(inputs.rglob(".*.tmp")))
            res["escapes"] += any(e.exists() for e in escapes) or tree(inputs) != before
    print(json.dumps(res))


if __name__ == "__main__":
    main()
