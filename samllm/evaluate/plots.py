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
    """SAM parameters of the first set that predicts them: against the true fits, one panel per parameter
    with the identity line, where the dataset is known (--against); else |W| vs D and |W| vs |v0| of the
    predicted lane changes. None when no set has SAM parameters."""
    sam_sets = [s for s in sets if s.sam_params is not None and np.isfinite(s.sam_params).any()]
    if not sam_sets:
        return None
    s = sam_sets[0]
    p_all = np.asarray(s.sam_params, dtype=float)  # not None: sam_sets holds only sets with it
    if s.true_sam is not None and np.isfinite(s.true_sam).any():
        from samllm.vocab import SAM_PARAMS

        t_all = np.asarray(s.true_sam, dtype=float)
        units = {"W": "m", "D": "s", "v0": "m/s", "dvx": "m/s"}
        fig, axes = plt.subplots(1, 4, figsize=(16, 4.2))
        for k, (ax, name) in enumerate(zip(axes, SAM_PARAMS, strict=True)):
            for c in (1, 2):
                sel = (s.true_intention == c) & np.isfinite(p_all[:, k]) & np.isfinite(t_all[:, k])
                ax.scatter(
                    t_all[sel, k],
                    p_all[sel, k],
                    s=12,
                    alpha=0.6,
                    c=COLOURS[CLASSES[c]],
                    label=f"{CLASSES[c]} (n={int(sel.sum())})",
                )
            both = np.isfinite(p_all[:, k]) & np.isfinite(t_all[:, k])
            if both.any():
                lo = float(min(p_all[both, k].min(), t_all[both, k].min()))
                hi = float(max(p_all[both, k].max(), t_all[both, k].max()))
                ax.plot([lo, hi], [lo, hi], color="black", lw=0.8, ls=":", label="predicted = true")
            ax.set(
                xlabel=f"true {name} ({units[name]})", ylabel=f"predicted {name} ({units[name]})", title=name
            )
        axes[0].legend(fontsize=8)
        fig.suptitle(f"SAM parameters predicted by {s.name} against the true fits (true lane changes)")
        fig.tight_layout()
        return _save(fig, path, plt)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for c in (1, 2):
        sel = (s.pred_intention == c) & np.isfinite(p_all).all(axis=1)
        p = p_all[sel]
        name = CLASSES[c]
        axes[0].scatter(
            p[:, 1], np.abs(p[:, 0]), s=10, alpha=0.6, c=COLOURS[name], label=f"{name} (n={sel.sum()})"
        )
        axes[1].scatter(np.abs(p[:, 2]), np.abs(p[:, 0]), s=10, alpha=0.6, c=COLOURS[name], label=name)
    axes[0].set(xlabel="D (s)", ylabel="|W| (m)", title=f"SAM parameters predicted by {s.name}: W vs D")
    axes[1].set(xlabel="|v0| (m/s)", ylabel="|W| (m)", title="W vs v0")
    axes[0].legend()
    fig.tight_layout()
    return _save(fig, path, plt)


def _plot_error_vs_horizon(plt, sets: list[EvalSet], results: list[dict[str, Any]], path: Path) -> Path:
    """Lateral and longitudinal RMSE (m) at each evaluation time, lane changes (left and right pooled) and
    keep, one colour per predictor, with the number of samples behind each curve."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for s, r in zip(sets, results, strict=True):
        n_lc = sum(r["classes"][c]["n"] for c in ("left", "right"))
        n_keep = r["classes"]["keep"]["n"]
        for ax, key in zip(axes, ("lat_rmse_at", "lon_rmse_at"), strict=True):
            lc = _pooled_rmse(
                [r["classes"][c][key] for c in ("left", "right")],
                [r["classes"][c]["n"] for c in ("left", "right")],
            )
            (line,) = ax.plot(s.times, lc, marker="o", label=f"{s.name}: lane change (n={n_lc})")
            ax.plot(
                s.times,
                [v if v is not None else np.nan for v in r["classes"]["keep"][key]],
                marker="s",
                ls="--",
                color=line.get_color(),
                label=f"{s.name}: keep (n={n_keep})",
            )
    axes[0].set(xlabel="horizon (s)", ylabel="lateral RMSE (m)", title="Lateral error vs. horizon")
    axes[1].set(xlabel="horizon (s)", ylabel="longitudinal RMSE (m)", title="Longitudinal error vs. horizon")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path, plt)


def _pooled_rmse(per_class: list[list[float | None]], counts: list[int]) -> list[float]:
    """RMSE at each time over several classes, weighted by their sample counts (NaN where none has one)."""
    out = []
    for vals in zip(*per_class, strict=True):
        pairs = [(v, n) for v, n in zip(vals, counts, strict=True) if v is not None and n > 0]
        w = sum(n for _, n in pairs)
        out.append(float(np.sqrt(sum(n * v * v for v, n in pairs) / w)) if w else float("nan"))
    return out


def _plot_trajectories(plt, sets: list[EvalSet], path: Path, n_examples: int) -> Path | None:
    """Example samples of the first set, one row per true class (up to n_examples // 3 + 1 each, sharing
    the row's y scale): the history in grey (where the dataset is known), the truth in green, every
    predictor's path in its own colour, in the target frame (x along the road, y to the left). None when
    the first set is empty."""
    s = sets[0]
    per = max(1, int(np.ceil(n_examples / 3)))
    rows_idx = [(c, np.flatnonzero(s.true_intention == k)[:per]) for k, c in enumerate(CLASSES)]
    rows_idx = [(c, idx) for c, idx in rows_idx if len(idx)]
    if not rows_idx:
        return None
    cols = max(len(idx) for _, idx in rows_idx)
    fig, axes = plt.subplots(len(rows_idx), cols, figsize=(4.2 * cols, 3.0 * len(rows_idx)), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for r, (cname, idx) in enumerate(rows_idx):
        for ax_k in range(1, cols):
            axes[r, ax_k].sharey(axes[r, 0])
        for ax, i in zip(axes[r], idx, strict=False):
            h = s.hist_xy[i] if s.hist_xy is not None else None
            if h is not None and len(h):
                ax.plot(h[:, 0], h[:, 1], ".-", color="#7f7f7f", label="history")
            ax.plot(s.true_xy[i, :, 0], s.true_xy[i, :, 1], "o-", color="#2ca02c", label="truth", lw=2)
            ax.plot([0.0], [0.0], "k*", ms=9, label="now")
            for k, other in enumerate(sets):
                j = _index_of(other, s, i)  # predictors may cover different samples: matched by id
                if j is not None:
                    ax.plot(
                        other.pred_xy[j, :, 0],
                        other.pred_xy[j, :, 1],
                        "x--",
                        color=colours[k % len(colours)],
                        label=other.name,
                    )
            ax.set_title(f"{s.sample_ids[i]} (true {cname})" if s.sample_ids else f"true {cname}", fontsize=8)
            ax.set(xlabel="x (m, along the road)", ylabel="y (m, + left)")
        for ax in axes[r, len(idx) :]:
            ax.axis("off")
    axes[0, 0].legend(fontsize=7)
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
