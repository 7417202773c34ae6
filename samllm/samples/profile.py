"""What the scenes of a samples table look like at their time, per true class: the aggregate figures that
compare a simulated corpus with real scenes (LC-LLM's, DRIV-EX's) without copying any scene.

Per class (keep, left, right), each as median and 5th / 95th percentiles:
- `vy_toward`: lateral speed at the scene time toward the lane change (m/s; + = toward the new lane: vy for
  left changes, -vy for right ones; |vy| for keep samples);
- `hist_move`: lateral move over the history toward the lane change (m; hist_y[-1] - hist_y[0], signed
  the same way; its absolute value for keep samples);
- `offset_end`: lateral offset at the last answer time (m, ans4_y[-1], signed the same way);
- `speed`: vx (m/s);
- `leader_gap`: distance to the vehicle ahead (m): the stated distance of imported scenes (LC-LLM's integer
  metres), else the centre distance dx; scenes without a leader are left out and counted in `no_leader`;
- `leader_slower`: share of the scenes with a leader whose speed is below the target's;
- `truck`: share of trucks among the targets; `four_lanes`: share of scenes on 4-lane roads.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa

from samllm.vocab import INTENTION_NAMES

COLUMNS = (
    "intention",
    "vy",
    "vx",
    "hist_y",
    "ans4_y",
    "class",
    "num_lanes",
    "nb_ahead_dist",
    "nb_ahead_dx",
    "nb_ahead_vx",
)
FIGURES = ("vy_toward", "hist_move", "offset_end", "speed", "leader_gap")


def _pct(v: np.ndarray) -> dict[str, float | None]:
    v = v[np.isfinite(v)]
    if not len(v):
        return {"median": None, "p5": None, "p95": None}
    p5, med, p95 = np.percentile(v, [5, 50, 95])
    return {"median": round(float(med), 3), "p5": round(float(p5), 3), "p95": round(float(p95), 3)}


def _num(col: list) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in col], dtype=float)


def _last(col: list, k: int) -> np.ndarray:
    return np.array([np.nan if not v else float(v[k]) for v in col], dtype=float)


def scene_profile(samples: pa.Table) -> dict[str, dict[str, Any]]:
    """Aggregate figures per true class (see the module docstring) of `samples` (a samples table)."""
    cols = {
        c: samples.column(c).to_pylist() if c in samples.column_names else [None] * samples.num_rows
        for c in COLUMNS
    }
    ti = np.array([-1 if v is None else int(v) for v in cols["intention"]])
    sign = np.where(ti == 2, -1.0, 1.0)
    vy = _num(cols["vy"])
    move = _last(cols["hist_y"], -1) - _last(cols["hist_y"], 0)
    end = _last(cols["ans4_y"], -1)
    dist = _num(cols["nb_ahead_dist"])
    gap = np.where(np.isfinite(dist), dist, _num(cols["nb_ahead_dx"]))
    vx = _num(cols["vx"])
    lead_vx = _num(cols["nb_ahead_vx"])
    values = {
        "vy_toward": np.where(ti == 0, np.abs(vy), sign * vy),
        "hist_move": np.where(ti == 0, np.abs(move), sign * move),
        "offset_end": np.where(ti == 0, np.abs(end), sign * end),
        "speed": vx,
        "leader_gap": gap,
    }
    out: dict[str, dict[str, Any]] = {}
    for c, name in enumerate(INTENTION_NAMES):
        sel = ti == c
        n = int(sel.sum())
        row: dict[str, Any] = {"n": n}
        for fig in FIGURES:
            row[fig] = _pct(values[fig][sel])
        has_leader = sel & np.isfinite(gap)
        row["no_leader"] = int(n - has_leader.sum())
        row["leader_slower"] = (
            round(float(np.mean(lead_vx[has_leader] < vx[has_leader])), 3) if has_leader.any() else None
        )
        cls = [cols["class"][i] for i in np.flatnonzero(sel)]
        row["truck"] = round(float(np.mean([k == "truck" for k in cls])), 3) if n else None
        lanes = _num(cols["num_lanes"])[sel]
        row["four_lanes"] = (
            round(float(np.mean(lanes[np.isfinite(lanes)] == 4)), 3) if np.isfinite(lanes).any() else None
        )
        out[name] = row
    return out


def markdown(profiles: dict[str, dict[str, dict[str, Any]]]) -> str:
    """One table: a row per (source, class), the medians (p5-p95) of every figure and the shares."""

    def cell(p: dict[str, float | None]) -> str:
        if p["median"] is None:
            return "n/a"
        return f"{p['median']:.2f} ({p['p5']:.2f} to {p['p95']:.2f})"

    def share(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.0%}"

    lines = [
        "| source | class | n | vy toward the new lane (m/s) | history lateral move (m) | offset at +4 s (m) "
        "| speed (m/s) | leader gap (m) | leader slower | trucks | 4 lanes |",
        "|---" * 11 + "|",
    ]
    for source, prof in profiles.items():
        for name, row in prof.items():
            if not row["n"]:
                continue
            lines.append(
                f"| {source} | {name} | {row['n']} | "
                + " | ".join(cell(row[f]) for f in FIGURES)
                + f" | {share(row['leader_slower'])} | {share(row['truck'])} | {share(row['four_lanes'])} |"
            )
    return "\n".join(lines)
