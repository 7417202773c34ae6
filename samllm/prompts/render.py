"""Prompt and answer texts as chat messages (system, user, assistant); grammar in schemas/answer_grammar.md.

A sample row is a dict with the `samples` table's columns (see schemas/unified.json). Every number is
printed with a fixed number of decimals (DECIMALS), so render -> parse -> render is the identity.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from samllm.errors import SamllmError
from samllm.prompts.cot import KMH, thought_lines
from samllm.prompts.formats import BUILTIN, POINT_COLUMNS, get_format
from samllm.samples.slots import SLOT_LABELS, SLOTS, slot_column, slot_present
from samllm.timegrid import DEFAULT as DEFAULT_GRID
from samllm.timegrid import TimeGrid
from samllm.vocab import LABELS, SAM_PARAMS

#: The built-in answer formats (samllm.prompts.formats holds them as data; format_names() lists every one).
FORMATS: tuple[str, ...] = BUILTIN
#: How the scene (user message) is worded: samllm's own text, or LC-LLM's released data's (prompts.lcllm).
PROMPT_STYLES: tuple[str, ...] = ("samllm", "lcllm")
#: Bumped whenever a format's prompt or answer text changes (adapters record the version they learned).
FORMAT_VERSIONS: dict[str, int] = {f: get_format(f).version for f in BUILTIN}
#: Formats answering lane changes with SAM parameters instead of points.
SAM_FORMATS: tuple[str, ...] = tuple(f for f in BUILTIN if get_format(f).sam)
#: Formats whose point answers give x as the offset from constant velocity (x - vx * t), y as is: the model
#: then needs no multiplication of a speed it has never seen (keep-lane x at 4 s is ~100 m at 25 m/s).
CV_OFFSET_FORMATS: tuple[str, ...] = tuple(f for f in BUILTIN if get_format(f).cv_offset)
#: Formats whose point answers give x as the offset from constant acceleration (x - vx*t - ax*t^2/2): a
#: keep-lane vehicle that brakes or speeds up is then answered near 0 too (constant velocity misses it by
#: ax*8 m at 4 s).
CA_OFFSET_FORMATS: tuple[str, ...] = tuple(f for f in BUILTIN if get_format(f).ca_offset)
INTENTION_LABELS: dict[int, str] = LABELS
DECIMALS = 2
#: Number of answer points per format when the answer is a point list.
N_POINTS = {f: get_format(f).n_points for f in BUILTIN}
_NUMBER_WORDS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six", 7: "seven", 8: "eight"}
_CLASS_NAMES = {"car": "Car", "truck": "Truck", "bus": "Bus", "van": "Van", "motorcycle": "Motorcycle"}


def check_format(fmt: str) -> str:
    get_format(fmt)
    return fmt


def num(v: float) -> str:
    """A number with DECIMALS decimals; -0.00 is printed as 0.00 so parsing back re-renders identically."""
    s = f"{float(v):.{DECIMALS}f}"
    return s[1:] if s.startswith("-") and float(s) == 0 else s


def points_text(xs, ys) -> str:
    """`[(x1,y1), (x2,y2), ...]` (m)."""
    return "[" + ", ".join(f"({num(x)},{num(y)})" for x, y in zip(xs, ys, strict=True)) + "]"


def sam_text(params: dict[str, float]) -> str:
    """`W=1.85, D=2.50, v0=1.48, dvx=-0.12` (m, s, m/s, m/s)."""
    return f"W={num(params['W'])}, D={num(params['D'])}, v0={num(params['v0'])}, dvx={num(params['dvx'])}"


def _num_s(v: float) -> str:
    return f"{v:.1f}" if abs(v * 10 - round(v * 10)) < 1e-6 and v != round(v) else f"{v:g}"


def _answer_times_text(grid: TimeGrid, n: int) -> str:
    """'one every second (1, 2, 3, 4 s)' / 'one every 0.2 s (0.2, 0.4, ..., 4.0 s)' on the default grid."""
    times = grid.answer_times(n)
    step = grid.horizon_s / n
    every = "second" if abs(step - 1) < 1e-9 else f"{step:g} s"
    if grid.gap_s == 0 and step * 10 == round(step * 10) and step < 1:
        shown = [f"{v:.1f}" for v in (times[0], times[1])] + ["...", f"{times[-1]:.1f}"]
    elif n > 4:
        shown = [_num_s(times[0]), _num_s(times[1]), "...", _num_s(times[-1])]
    else:
        shown = [_num_s(v) for v in times]
    return f"one every {every} ({', '.join(shown)} s)"


def system_text(fmt: str, grid: TimeGrid | None = None) -> str:
    """The system message for answer format `fmt` on the time grid `grid` (task, coordinates, exact answer
    format). The default grid gives the text the shipped adapters learned."""
    check_format(fmt)
    grid = grid or DEFAULT_GRID
    spec = get_format(fmt)
    n = spec.n_points
    when = _answer_times_text(grid, n)
    span = (
        f"over the next {grid.horizon_s:g} seconds"
        if grid.gap_s == 0
        else f"from {grid.gap_s:g} s to {grid.end_s:g} s after now"
    )
    example = "[(x1,y1), (x2,y2), (x3,y3), (x4,y4)]" if n == 4 else "[(x1,y1), (x2,y2), ..., (x20,y20)]"
    lines = [
        "You are an expert driving-prediction model. From the description of a highway scene, predict the "
        f"lane-change intention of the target vehicle and its trajectory {span}.",
        "Coordinates: x points along the target's direction of travel and y across it, +y to the target's "
        "left; the target's current position is (0.00,0.00); distances in metres, numbers with two decimals.",
        "Answer in exactly this format:",
        "Thought:",
        "- Notable features: <features separated by '; '>",
        "- Potential behavior: <behavior>",
        "Final Answer:",
        '- Intention: "<0: Keep lane | 1: Left lane change | 2: Right lane change>"',
    ]
    if spec.sam:
        offsets, shown = "", example
        if spec.cv_offset:
            offsets, shown = (
                ", x as the offset from constant velocity: dx = x - vx*t (m), y as is",
                example.replace("x", "dx"),
            )
        elif spec.ca_offset:
            offsets, shown = (
                ", x as the offset from constant acceleration: dx = x - vx*t - ax*t^2/2 (m), y as is",
                example.replace("x", "dx"),
            )
        lines += [
            f'- Trajectory: "{shown}" (keep lane: {n} points, {when}{offsets})',
            '- SAM: "W=<m>, D=<s>, v0=<m/s>, dvx=<m/s>" (lane change, instead of the trajectory: the '
            "sinusoidal acceleration model of the rest of the lane change from now on: lateral displacement "
            "W (+ left), duration D, lateral speed v0, longitudinal speed change dvx)",
        ]
    else:
        lines.append(f'- Trajectory: "{example}" ({n} points, {when})')
    return "\n".join(lines)


def check_prompt_style(style: str) -> str:
    if style not in PROMPT_STYLES:
        raise SamllmError(f"unknown prompt style {style!r}; styles are {', '.join(PROMPT_STYLES)}")
    return style


def user_text(row: dict[str, Any], style: str = "samllm") -> str:
    """The scene description of one sample (the user message) in prompt style `style`.

    The samllm style omits what a row does not know (null fields of imported scenes: ay, the distance of
    a side neighbour); the lcllm style is LC-LLM's wording (samllm.prompts.lcllm.scene_text).
    """
    if check_prompt_style(style) == "lcllm":
        from samllm.prompts.lcllm import scene_text

        return scene_text(row)
    n_lanes = int(row["num_lanes"])
    words = _NUMBER_WORDS.get(n_lanes, str(n_lanes))
    pos = row.get("lane_position") or "unknown"
    where = "on the only lane" if pos == "only" else f"at the {pos} lane"
    cls = _CLASS_NAMES.get(row["class"], str(row["class"]).capitalize())
    hist_t = np.asarray(row["hist_t"], dtype=float)
    step = hist_t[1] - hist_t[0] if len(hist_t) > 1 else 0.0
    lines = [
        f"The target vehicle is driving on a {words}-lane highway, located {where}.",
        f"Target vehicle: {cls}, length {num(row['length'])} m, width {num(row['width'])} m.",
        f"Velocity (km/h): vx={num(row['vx'] * KMH)}, vy={num(row['vy'] * KMH)}.",
        f"Acceleration (m/s^2): ax={num(row['ax'])}"
        + (f", ay={num(row['ay'])}." if row.get("ay") is not None else "."),
        f"Past positions over the last {num(-hist_t[0])} s, one every {num(step)} s, the last is now: "
        + points_text(row["hist_x"], row["hist_y"]),
    ]
    nb = []
    for slot in SLOTS:
        if not slot_present(row, slot):
            continue
        ncls = _CLASS_NAMES.get(str(row.get(slot_column(slot, "class"))), "Vehicle")
        dx = row.get(slot_column(slot, "dx"))
        nb.append(
            f"- {SLOT_LABELS[slot]}: {ncls}, speed {num(row[slot_column(slot, 'vx')] * KMH)} km/h"
            + (f", distance {num(dx)} m" if dx is not None else "")
        )
    if nb:
        lines.append("Surrounding vehicles within 200 m (speed along x, distance along x, + ahead):")
        lines += nb
    else:
        lines.append("Surrounding vehicles within 200 m: none.")
    return "\n".join(lines)


def _answer_body(row: dict[str, Any], fmt: str, intention: int, grid: TimeGrid | None = None) -> str:
    spec = get_format(fmt)
    if spec.sam and intention in (1, 2):
        params = {k: row[f"sam_{k}"] for k in SAM_PARAMS}
        if any(v is None or not np.isfinite(v) for v in params.values()):
            raise SamllmError(f"sample {row.get('sample_id')}: no fitted SAM parameters for a lane change")
        return f'- SAM: "{sam_text(params)}"'
    cx, cy = POINT_COLUMNS[spec.n_points]
    if row.get(cx) is None:
        raise SamllmError(f"sample {row.get('sample_id')}: no ground-truth answer points ({cx})")
    xs = np.asarray(row[cx], dtype=float)
    if spec.cv_offset or spec.ca_offset:
        ax = float(row["ax"]) if spec.ca_offset else 0.0
        xs = xs - spec.baseline_x(float(row["vx"]), ax, answer_point_times(row, len(xs), grid))
    return f'- Trajectory: "{points_text(xs, row[cy])}"'


def answer_point_times(row: dict[str, Any], n_points: int, grid: TimeGrid | None = None) -> np.ndarray:
    """Times (s after the reference time) of a row's n answer points: the truth's own grid when the row
    holds one of that length (gt_t), else the time grid's answer times."""
    gt_t = row.get("gt_t")
    if gt_t is not None and len(gt_t) == n_points:
        return np.asarray(gt_t, dtype=float)
    return (grid or DEFAULT_GRID).answer_times(n_points)


def answer_text(row: dict[str, Any], fmt: str, grid: TimeGrid | None = None) -> str:
    """The assistant message: rule-based thought, then the final answer in format `fmt`.

    Raises:
        SamllmError: the row has no intention label or lacks the values the format needs.
    """
    check_format(fmt)
    intention = row.get("intention")
    if intention is None:
        raise SamllmError(
            f"sample {row.get('sample_id')}: no intention label (built with with_future=False?)"
        )
    intention = int(intention)
    features, behavior = thought_lines(row, intention)
    return "\n".join(
        [
            "Thought:",
            f"- Notable features: {features}",
            f"- Potential behavior: {behavior}",
            "Final Answer:",
            f'- Intention: "{intention}: {INTENTION_LABELS[intention]}"',
            _answer_body(row, fmt, intention, grid),
        ]
    )


def build_prompt_messages(
    sample_row: dict[str, Any], fmt: str, style: str = "samllm", grid: TimeGrid | None = None
) -> list[dict[str, str]]:
    """System + user messages (for inference): no ground truth is read. The system message is samllm's
    for the answer format `fmt` on the samples' time grid `grid` in either prompt style (it defines the
    answer the model writes)."""
    return [
        {"role": "system", "content": system_text(fmt, grid)},
        {"role": "user", "content": user_text(sample_row, style)},
    ]


def build_messages(
    sample_row: dict[str, Any], fmt: str, style: str = "samllm", grid: TimeGrid | None = None
) -> list[dict[str, str]]:
    """System, user and assistant messages (for training)."""
    return build_prompt_messages(sample_row, fmt, style, grid) + [
        {"role": "assistant", "content": answer_text(sample_row, fmt, grid)}
    ]
