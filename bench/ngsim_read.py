"""Benchmark: reading an NGSIM trajectory export with samllm vs. pandas.read_csv of the same file (issue 25).

Generates a synthetic NGSIM-like file (the combined CSV export's 25 columns with a header, or the original
whitespace-separated .txt): vehicles 50 s long on six lanes, 10 % changing lanes, in 15-minute periods whose
Vehicle_IDs restart, of `--rows` rows or about `--mb` megabytes. Then runs, each in a fresh process so the
peak RSS is its own:
  1. pandas.read_csv of the file (the floor a user knows; sep=r"\\s+" without header for the .txt),
  2. samllm's parse alone (samllm.converters.ngsim_parse.parse_file: the streamed, checked columns),
  3. samllm's reader (NGSIMSource().read: every Recording built and validated, one at a time),
and prints CPU seconds (user + system of the child) per million rows, the ratio to pandas and the peak RSS.
Targets: the reader <= 3x pandas' CPU; peak RSS <= 1.5 GB on a 1 GB export.

Usage: python bench/ngsim_read.py [--rows N | --mb MB] [--kind csv|txt] [--workdir DIR] [--repeat N]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: Frames per synthetic vehicle (50 s at 10 Hz) and vehicles per 15-minute period.
FRAMES = 500
PER_PERIOD = 2000
T0_MS = 1118847000000

PANDAS = {
    "csv": "import sys, pandas as pd; df = pd.read_csv(sys.argv[1]); print(len(df))",
    "txt": "import sys, pandas as pd; print(len(pd.read_csv(sys.argv[1], sep=r'\\s+', header=None)))",
}
PARSE = (
    "import sys; from samllm.converters.ngsim_parse import parse_file; print(parse_file(sys.argv[1]).rows)"
)
READ = (
    "import sys, warnings; warnings.simplefilter('ignore')\n"
    "from samllm.converters.ngsim_source import NGSIMSource\n"
    "print(sum(len(r) for r in NGSIMSource().read(__import__('pathlib').Path(sys.argv[1]))))"
)


def synthetic_columns(rows: int, seed: int = 0) -> dict[str, np.ndarray]:
    """NGSIM's 18 columns (feet, ft/s, ms) for `rows // FRAMES` vehicles of FRAMES frames each."""
    rng = np.random.default_rng(seed)
    n = max(1, rows // FRAMES)
    veh = np.arange(n)
    period, vid = veh // PER_PERIOD, veh % PER_PERIOD + 1
    start = rng.integers(1, 9000 - FRAMES, n)
    k = np.tile(np.arange(FRAMES), n)
    v = np.repeat(veh, FRAMES)
    frame = start[v] + k
    lane0 = rng.integers(1, 7, n)
    step = np.where(rng.random(n) < 0.1, np.where(lane0 > 1, -1, 1), 0)
    # the lateral centre moves to the next lane over 4 s around frame 250 of a changing vehicle
    shift = np.clip((k - 230) / 40.0, 0.0, 1.0) * step[v]
    lx = 6.0 + 12.0 * (lane0[v] - 1 + shift) + rng.normal(0.0, 0.3, len(k))
    lane = np.floor(lx / 12.0).astype(np.int64) + 1
    speed = rng.uniform(20.0, 70.0, n)
    ly = rng.uniform(0, 300, n)[v] + speed[v] * k / 10.0
    length = np.round(rng.uniform(10, 50, n), 1)
    return {
        "Vehicle_ID": vid[v],
        "Frame_ID": frame,
        "Total_Frames": np.full(len(k), FRAMES),
        "Global_Time": T0_MS + period[v] * 900_000 + frame * 100,
        "Local_X": np.round(lx, 3),
        "Local_Y": np.round(ly, 3),
        "Global_X": np.round(6451000.0 + lx, 3),
        "Global_Y": np.round(1873000.0 + ly, 3),
        "v_Length": length[v],
        "v_Width": np.full(len(k), 6.5),
        "v_Class": np.where(length > 30, 3, 2)[v],
        "v_Vel": np.round(speed[v], 2),
        "v_Acc": np.zeros(len(k)),
        "Lane_ID": lane,
        "Preceding": np.zeros(len(k), dtype=np.int64),
        "Following": np.zeros(len(k), dtype=np.int64),
        "Space_Headway": np.zeros(len(k)),
        "Time_Headway": np.zeros(len(k)),
    }


def write_file(path: Path, rows: int, kind: str) -> int:
    """Write the synthetic file with pyarrow's CSV writer; the number of rows written."""
    import pyarrow as pa
    import pyarrow.csv as pcsv

    cols = synthetic_columns(rows)
    table = pa.table(cols)
    if kind == "csv":  # the combined export's extra columns
        n = table.num_rows
        table = table.append_column("Location", pa.array(np.full(n, "us-101")))
        for name in ("O_Zone", "D_Zone", "Int_ID", "Section_ID", "Direction", "Movement"):
            table = table.append_column(name, pa.nulls(n, pa.string()))
        opts = pcsv.WriteOptions(include_header=True, quoting_style="needed")
    else:
        opts = pcsv.WriteOptions(include_header=False, delimiter=" ", quoting_style="none")
    pcsv.write_csv(table, str(path), opts)
    return table.num_rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", type=int, default=2_000_000, help="rows of the synthetic file")
    ap.add_argument("--mb", type=float, default=None, help="size of the file instead (MB, about)")
    ap.add_argument("--kind", choices=("csv", "txt"), default="csv")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=1)
    ns = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from convert import best

    work = ns.workdir or Path(tempfile.mkdtemp(prefix="samllm-bench-ngsim-"))
    work.mkdir(parents=True, exist_ok=True)
    path = work / f"trajectories.{ns.kind}"
    rows = ns.rows
    if ns.mb is not None:  # bytes per row measured on a small file of the same kind
        probe = write_file(work / f"probe.{ns.kind}", 10 * FRAMES, ns.kind)
        rows = int(ns.mb * 1e6 / ((work / f"probe.{ns.kind}").stat().st_size / probe))
    t = time.perf_counter()
    rows = write_file(path, rows, ns.kind)
    size = path.stat().st_size / 1e6
    print(f"file: {ns.kind}, {rows} rows, {size:.1f} MB (generated in {time.perf_counter() - t:.1f} s)")
    py = sys.executable
    runs = {
        "pandas.read_csv (baseline)": best([py, "-c", PANDAS[ns.kind], str(path)], ns.repeat),
        "samllm parse (columns)": best([py, "-c", PARSE, str(path)], ns.repeat),
        "samllm reader (Recordings)": best([py, "-c", READ, str(path)], ns.repeat),
    }
    base = runs["pandas.read_csv (baseline)"]["cpu"]
    print(f"{'step':<30}{'CPU s':>8}{'CPU s/M rows':>14}{'wall s':>8}{'peak RSS MB':>13}{'x pandas CPU':>14}")
    for name, r in runs.items():
        per_m = r["cpu"] / (rows / 1e6)
        print(
            f"{name:<30}{r['cpu']:>8.2f}{per_m:>14.2f}{r['wall']:>8.2f}{r['rss_mb']:>13.0f}"
            f"{r['cpu'] / base:>14.2f}"
        )
    rss = runs["samllm reader (Recordings)"]["rss_mb"]
    print(f"reader peak RSS {rss:.0f} MB on a {size:.0f} MB file (target <= 1500 MB on a 1 GB export)")


if __name__ == "__main__":
    main()
