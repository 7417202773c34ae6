"""Quality gates (`samllm evaluate --fail-under acc=0.97,lat4=0.40`): exit code 1 when a gate fails."""

from __future__ import annotations

import math
from typing import Any

from samllm.errors import SamllmError

# name -> (description, how to read it from an evaluate() result, True if higher is better)
GATES: dict[str, tuple[str, Any, bool]] = {
    "acc": ("overall intention accuracy (at least)", lambda r: r["overall_accuracy"], True),
    "acc_keep": ("keep-lane accuracy (at least)", lambda r: r["classes"]["keep"]["accuracy"], True),
    "acc_left": ("left lane-change accuracy (at least)", lambda r: r["classes"]["left"]["accuracy"], True),
    "acc_right": ("right lane-change accuracy (at least)", lambda r: r["classes"]["right"]["accuracy"], True),
    "lat4": (
        "lane-change lateral RMSE at the last time point, m (at most)",
        lambda r: r["lc_lat_rmse_last"],
        False,
    ),
    "lat4_keep": (
        "keep-lane lateral RMSE at the last time point, m (at most)",
        lambda r: r["keep_lat_rmse_last"],
        False,
    ),
    "lon4_keep": (
        "keep-lane longitudinal RMSE at the last time point, m (at most)",
        lambda r: r["classes"]["keep"]["lon_rmse_at"][-1],
        False,
    ),
    "parse": (
        "share of answers that parsed (at least)",
        lambda r: 1 - r["parse_failures"] / r["samples"] if r["samples"] else None,
        True,
    ),
}


def parse_gates(text: str | None) -> dict[str, float]:
    """'acc=0.97,lat4=0.40' -> {'acc': 0.97, 'lat4': 0.4}.

    Raises:
        SamllmError: unknown gate name, a value that is not a finite number, a gate given twice, or an
            empty (or blank) gate list: each would let a CI run pass without the check it asked for.
    """
    if text is None:
        return {}
    if not text.strip():
        raise SamllmError(
            "--fail-under: empty gate list; give e.g. acc=0.9,lat4=0.35 or leave the option out"
        )
    out: dict[str, float] = {}
    for part in text.split(","):
        name, sep, value = part.strip().partition("=")
        if not sep or name not in GATES:
            known = ", ".join(f"{k} ({v[0]})" for k, v in GATES.items())
            raise SamllmError(f"--fail-under: bad gate {part.strip()!r}; known gates: {known}")
        try:
            limit = float(value)
        except ValueError:
            raise SamllmError(f"--fail-under: {name} needs a number, got {value!r}") from None
        if not math.isfinite(limit):
            raise SamllmError(
                f"--fail-under: {name} needs a finite number, got {value!r} (NaN never fails a gate)"
            )
        if name in out:
            raise SamllmError(f"--fail-under: gate {name} given twice")
        out[name] = limit
    return out


def check_gates(result: dict[str, Any], gates: dict[str, float]) -> list[str]:
    """Failed gates of one predictor's result, as messages (empty: all passed)."""
    failed = []
    for name, limit in gates.items():
        desc, get, higher = GATES[name]
        value = get(result)
        if value is not None and not math.isfinite(value):
            value = None  # a NaN figure fails its gate rather than passing it
        if value is None or (value < limit if higher else value > limit):
            shown = "n/a" if value is None else f"{value:.4f}"
            failed.append(
                f"{result['predictor']}: {name} = {shown}, gate {'>=' if higher else '<='} {limit} ({desc})"
            )
    return failed
