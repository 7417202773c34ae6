"""Benchmark: prediction-sample extraction + SAM fitting on a highD-sized recording (issue: dataset).

Generates a deterministic highD-sized recording (1,100 vehicles, 25,000 frames, ~400k rows, ~120 lane
changes) with samllm.synthetic and converts it (not timed), then measures CPU seconds
(time.process_time, this process) of:
  1. build_recording_samples: events, keep-lane sampling, scene features, ground truth, SAM fit
     (target <= 2 CPU-s);
  2. batched samllm.sam.fit on N lane-change fitting problems (the recording's lane changes, replicated
     with 2 cm lateral noise) (target >= 5,000 fits/s), against
  3. scipy.optimize.least_squares called once per sample on a subset, same objective, bounds and start;
     prints the speed-up and how close the two fits are (RMSE and parameter differences).

Usage: python bench/dataset.py [--fits N] [--scipy-fits M] [--model consistent] [--seed S]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.compute as pc

from samllm import sam
from samllm.converters import highd
from samllm.samples.build import build_recording_samples
from samllm.samples.config import SampleConfig
from samllm.synthetic import write_synthetic_highd


def cpu(fn, *args, **kw):
    t0 = time.process_time()
    out = fn(*args, **kw)
    return out, time.process_time() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fits", type=int, default=20000)
    ap.add_argument("--scipy-fits", type=int, default=300)
    ap.add_argument("--model", default=sam.DEFAULT_MODEL, choices=list(sam.MODELS))
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--repeat", type=int, default=3, help="repeats of the timed steps; the best is reported")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        prefix = write_synthetic_highd(
            Path(tmp), num_vehicles=1100, num_frames=25000, lane_change_share=0.11, seed=args.seed
        )
        rec = highd.read_recording(highd.find_recordings(prefix)[0])
    cfg = SampleConfig(sam_model=args.model)
    runs = [cpu(build_recording_samples, rec, cfg) for _ in range(args.repeat)]
    (table, stats), t_build = runs[0][0], min(r[1] for r in runs)
    s = stats["samples"]
    print(
        f"recording: {rec.tracks.num_rows} rows, {rec.agents.num_rows} vehicles, "
        f"{stats['lane_change_events']} lane changes"
    )
    print(f"samples: keep {s['keep']}, left {s['left']}, right {s['right']}; dropped {stats['dropped']}")
    print(
        f"extract + fit: {t_build:.3f} CPU-s (target <= 2.0: {'met' if t_build <= 2.0 else 'MISSED'}, "
        f"{t_build / 2.0:.2f}x of the budget)"
    )

    from samllm.dataset import add_texts

    _, t_text = cpu(add_texts, table)
    print(f"(not in the target) prompt + 3 answer texts for {table.num_rows} samples: {t_text:.3f} CPU-s")

    lc = table.filter(pc.greater(table["intention"], 0))
    k = len(lc["gt_t"][0].as_py())
    t = np.asarray(lc["gt_t"][0].as_py())
    gy = pc.list_flatten(lc["gt_y"]).to_numpy().reshape(-1, k)
    gx = pc.list_flatten(lc["gt_x"]).to_numpy().reshape(-1, k)
    vx = lc["vx"].to_numpy()
    rng = np.random.default_rng(args.seed)
    pick = rng.integers(0, len(lc), args.fits)
    y = gy[pick] + rng.normal(0, 0.02, (args.fits, k))
    x, v = gx[pick], vx[pick]
    fits = [cpu(sam.fit, args.model, t, y, x, v) for _ in range(args.repeat)]
    res, t_fit = fits[0][0], min(f[1] for f in fits)
    rate = args.fits / t_fit
    print(
        f"batched fit: {args.fits} fits in {t_fit:.3f} CPU-s = {rate:,.0f} fits/s "
        f"(target >= 5,000: {'met' if rate >= 5000 else 'MISSED'}, {rate / 5000:.1f}x); success "
        f"{res.success.mean():.4f}"
    )

    m = args.scipy_fits
    ref, t_ref = cpu(sam.fit_scipy, args.model, t, y[:m], x[:m], v[:m])
    rate_ref = m / t_ref
    d_rmse = np.abs(res.rmse[:m] - ref.rmse)
    d_par = np.abs(res.params[:m] - ref.params).max(axis=1)
    print(
        f"scipy least_squares per sample: {m} fits in {t_ref:.3f} CPU-s = {rate_ref:,.0f} fits/s; "
        f"batched speed-up {rate / rate_ref:.1f}x"
    )
    print(
        f"same fit: |RMSE diff| max {d_rmse.max():.2e} m, median {np.median(d_rmse):.2e} m; "
        f"|param diff| median {np.median(d_par):.2e}, max {d_par.max():.2e}; batched RMSE <= scipy + 1e-6 "
        f"in {np.mean(res.rmse[:m] <= ref.rmse + 1e-6):.1%} of samples"
    )
    ref_data, _ = cpu(sam.fit_scipy, args.model, t, y[:m], x[:m], v[:m], start="data")
    worse = np.mean(ref_data.rmse > res.rmse[:m] + 1e-4)
    print(
        "(scipy from the plain data-driven start instead of the grid start: worse by > 0.1 mm in "
        f"{worse:.1%})"
    )


if __name__ == "__main__":
    main()
