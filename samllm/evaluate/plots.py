"""PNG plots of an evaluation: SAM parameter clusters, predicted vs. true trajectories, error vs. horizon.

matplotlib is an optional dependency (extra `plot`); without it `write_plots` says so and returns nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from samllm.evaluate.metrics import CLASSES, EvalSet

COLOURS = {"keep": "#7f7f7f", "left": "#d62728", "right": "#1f77b4"}


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


def write_plots(
    sets: list[EvalSet], results: list[dict[str, Any]], outdir: Path, n_examples: int = 6
) -> list[Path]:
    """Write sam_params.png, trajectories.png and error_vs_horizon.png into `outdir`; returns their paths."""
    plt = _pyplot()
    if plt is None:
        return []
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    written = [
        _plot_sam_params(plt, sets, outdir / "sam_params.png"),
        _plot_error_vs_horizon(plt, sets, results, outdir / "error_vs_horizon.png"),
        _plot_trajectories(plt, sets, outdir / "trajectories.png", n_examples),
    ]
    return [p for p in written if p is not None]


def _plot_sam_params(plt, sets: list[EvalSet], path: Path) -> Path | None:
    """|W| vs D and |W| vs |v0| of the first set with SAM parameters (None when no set has them)."""
    sam_sets = [s for s in sets if s.sam_params is not None and np.isfinite(s.sam_params).any()]
    if not sam_sets:
        return None
    s = sam_sets[0]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for c in (1, 2):
        sam_params = np.asarray(s.sam_params, dtype=float)  # not None: sam_sets holds only sets with it
        sel = (s.pred_intention == c) & np.isfinite(sam_params).all(axis=1)
        p = sam_params[sel]
        name = CLASSES[c]
        axes[0].scatter(
            p[:, 1], np.abs(p[:, 0]), s=10, alpha=0.6, c=COLOURS[name], label=f"{name} ({sel.sum()})"
        )
        axes[1].scatter(np.abs(p[:, 2]), np.abs(p[:, 0]), s=10, alpha=0.6, c=COLOURS[name], label=name)
    axes[0].set(xlabel="D (s)", ylabel="|W| (m)", title=f"SAM parameters predicted by {s.name}: W vs D")
    axes[1].set(xlabel="|v0| (m/s)", ylabel="|W| (m)", title="W vs v0")
    axes[0].legend()
    fig.tight_layout()
    return _save(fig, path, plt)


def _plot_error_vs_horizon(plt, sets: list[EvalSet], results: list[dict[str, Any]], path: Path) -> Path:
    """Lateral RMSE (m) at each evaluation time, lane changes and keep, one colour per predictor."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for s, r in zip(sets, results, strict=True):
        lc = [r["classes"][c]["lat_rmse_at"] for c in ("left", "right")]
        keep = r["classes"]["keep"]["lat_rmse_at"]
        lc_mean = [_mean_or_nan([v for v in vals if v is not None]) for vals in zip(*lc, strict=True)]
        (line,) = ax.plot(s.times, lc_mean, marker="o", label=f"{s.name}: lane change")
        ax.plot(
            s.times,
            [v if v is not None else np.nan for v in keep],
            marker="s",
            ls="--",
            color=line.get_color(),
            label=f"{s.name}: keep",
        )
    ax.set(xlabel="horizon (s)", ylabel="lateral RMSE (m)", title="Lateral error vs. horizon")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path, plt)


def _plot_trajectories(plt, sets: list[EvalSet], path: Path, n_examples: int) -> Path | None:
    """Up to n_examples samples of the first set (half lane changes), truth and every predictor's
    trajectory in the target frame (None when the first set is empty)."""
    s = sets[0]
    lc_idx = np.flatnonzero(s.true_intention > 0)[: n_examples // 2]
    keep_idx = np.flatnonzero(s.true_intention == 0)[: n_examples - len(lc_idx)]
    idx = np.r_[lc_idx, keep_idx].astype(int)
    if not len(idx):
        return None
    cols = min(3, len(idx))
    rows = int(np.ceil(len(idx) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    for ax, i in zip(axes.flat, idx, strict=False):
        ax.plot(s.true_xy[i, :, 0], s.true_xy[i, :, 1], "o-", color="#1f77b4", label="ground truth")
        for other in sets:
            # Predictors may cover different samples: match them by id.
            j = _index_of(other, s, i)
            if j is not None:
                ax.plot(other.pred_xy[j, :, 0], other.pred_xy[j, :, 1], "x--", label=other.name)
        title = CLASSES[int(s.true_intention[i])]
        if s.sample_ids:
            title = f"{s.sample_ids[i]} ({title})"
        ax.set_title(title, fontsize=8)
        ax.set(xlabel="x (m)", ylabel="y (m, +left)")
    for ax in list(axes.flat)[len(idx) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path, plt)


def _index_of(other: EvalSet, ref: EvalSet, i: int) -> int | None:
    if other is ref:
        return i
    if other.sample_ids is None or ref.sample_ids is None:
        return i if i < len(other.true_intention) else None
    try:
        return other.sample_ids.index(ref.sample_ids[i])
    except ValueError:
        return None


def _save(fig, path: Path, plt) -> Path:
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


def _mean_or_nan(values: list[float]) -> float:
    """Mean of the finite values; NaN (a gap in the plot) when there are none."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")
