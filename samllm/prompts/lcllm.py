"""LC-LLM's wording of a scene, its system text and its whole training record (Llama-2 chat), so that
samllm can render its samples as LC-LLM's released highD data words them and import such data
(samllm.converters.lcllm). The one place that spells LC-LLM's text; see ../shared/reference/lc-llm.md.

Units as LC-LLM prints them: speeds in km/h; `ax`/`ay` in km/h per second (LC-LLM's own, undocumented
unit: divide by 3.6 for m/s²); positions and sizes in m with two decimals; neighbour distances as unsigned
integers in m (front slots ahead, rear slots behind, the side slots without a sign; samllm renders
|dx| rounded, as the definition, centre to centre or gap, is not stated). The history's last point is
printed `(0.0,0.0)`. Where `ay` is unknown (imported scenes with LC-LLM's `ay = -ax` defect), `-ax` is
printed, as LC-LLM's data does, so imported scenes re-render byte for byte.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from samllm.samples.slots import slot_column, slot_present
from samllm.vocab import LABELS

KMH = 3.6
#: Slot names as LC-LLM's text spells them, in its order (the importer also accepts ALIASES).
SLOT_NAMES: dict[str, str] = {
    "ahead": "Front side",
    "behind": "Back side",
    "left_front": "Left front",
    "left": "Left side",
    "left_rear": "Left rear",
    "right_front": "Right front",
    "right": "Right side",
    "right_rear": "Right rear",
}
#: Other spellings of the slot names seen in derived copies of the data.
ALIASES: dict[str, str] = {"Ahead": "ahead", "Behind": "behind", "Left": "left", "Right": "right"}
#: Sign of the along-road offset of each slot: +1 ahead, -1 behind, 0 unknown (alongside).
SLOT_SIGN: dict[str, int] = {
    "ahead": 1,
    "behind": -1,
    "left_front": 1,
    "left": 0,
    "left_rear": -1,
    "right_front": 1,
    "right": 0,
    "right_rear": -1,
}
LANE_WORDS: dict[int, str] = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}
CLASS_WORDS: dict[str, str] = {"car": "Car", "truck": "Truck"}
INTENTION_LABELS: dict[int, str] = LABELS

SYSTEM_TEXT = (
    "Role: You are an expert driving prediction model of an autonomous driving system, that can predict the "
    "future driving intention and future 4-second driving trajectory for a given target vehicle, avoiding "
    "collision with other vehicles and obstacles on the road.\n"
    "Context: \n"
    "- Coordinates: Y-axis is perpendicular, and X-axis is parallel to the direction target vehicle is "
    "facing. target vehicle's current position is (0,0). Positive values on the y-axis represent the left "
    "side of the target vehicle, and negative values on the y-axis represent the right side of the vehicle.\n"
    "Output: \n"
    "- Thought:\n"
    "  - Notable features\n"
    "  - Potential behaviors\n"
    "- Final Answer:\n"
    "  - Intention:\n"
    "  - 0: Keep lane; 1: Left lane change; 2: Right lane change. The final answer should be one of the "
    "three modes.\n"
    "  - Trajectory (MOST IMPORTANT): 4 points, one every 1 second\n"
    "  - [(x1,y1), (x2,y2), (x3,y3), (x4,y4)]"
)
RECORD_START = "<s>[INST] <<SYS>>"
SYS_END = "\n<</SYS>>\n\n"
INST_END = " [/INST]"
RECORD_END = "\n </s>"

ROAD_LINE = "The target vehicle is driving on a {lanes}-lane highway, located at the {position} lane."
TARGET_HEADER = "The information of target vehicle is as follow:"
VELOCITY_LINE = "  - Velocity(km/h): vx={vx}, vy={vy}"
ACCEL_LINE = "  - Accelaration: ax={ax}, ay={ay}"
TYPE_LINE = "  - Type: {cls}, with width of {width} m and length of {length} m"
HISTORY_LINE = "  - Historical position of the last {seconds} seconds (One point every {step}s): {points}"
NEIGHBOURS_HEADER = "The information of its surrounding vehicles (with a range of 200m) are listed as follow:"
NEIGHBOUR_LINE = "  - {slot}: a {cls} traveling at {speed} km/h of X-axis, with a distance of {dist} m."


def f2(v: float) -> str:
    """Two decimals as Python prints them (LC-LLM's data keeps "-0.00")."""
    return f"{float(v):.2f}"


def short(v: float) -> str:
    """`2`, `0.4`: a number without trailing zeros (the history's length and step)."""
    return f"{float(v):g}"


def history_points(xs, ys) -> str:
    """`[(x,y), ..., (0.0,0.0)]`: two decimals, the last point (the target now) as LC-LLM prints it."""
    pts = [f"({f2(x)},{f2(y)})" for x, y in zip(xs[:-1], ys[:-1], strict=True)]
    x, y = xs[-1], ys[-1]
    pts.append("(0.0,0.0)" if x == 0 and y == 0 else f"({f2(x)},{f2(y)})")
    return "[" + ", ".join(pts) + "]"


def points(xs, ys) -> str:
    """`[(x1,y1), (x2,y2), ...]` with two decimals (the answer's trajectory)."""
    return "[" + ", ".join(f"({f2(x)},{f2(y)})" for x, y in zip(xs, ys, strict=True)) + "]"


def neighbour_distance(row: dict[str, Any], slot: str) -> int:
    """The unsigned integer distance LC-LLM prints: the source's own (`nb_<slot>_dist`) or |dx| rounded."""
    dist = row.get(slot_column(slot, "dist"))
    if dist is None:
        dist = abs(float(row[slot_column(slot, "dx")]))
    return int(round(float(dist)))


def scene_text(row: dict[str, Any]) -> str:
    """The scene (user turn) of one sample, worded as LC-LLM's data words it; ends with a newline."""
    n_lanes = int(row["num_lanes"])
    position = row.get("lane_position") or "middle"
    hist_t = np.asarray(row["hist_t"], dtype=float)
    step = hist_t[1] - hist_t[0] if len(hist_t) > 1 else 0.0
    ax = float(row["ax"]) * KMH
    ay = -ax if row.get("ay") is None else float(row["ay"]) * KMH
    lines = [
        ROAD_LINE.format(lanes=LANE_WORDS.get(n_lanes, str(n_lanes)), position=position),
        TARGET_HEADER,
        VELOCITY_LINE.format(vx=f2(row["vx"] * KMH), vy=f2(row["vy"] * KMH)),
        ACCEL_LINE.format(ax=f2(ax), ay=f2(ay)),
        TYPE_LINE.format(
            cls=CLASS_WORDS.get(row["class"], str(row["class"]).capitalize()),
            width=f2(row["width"]),
            length=f2(row["length"]),
        ),
        HISTORY_LINE.format(
            seconds=short(-hist_t[0]),
            step=short(round(step, 6)),
            points=history_points(row["hist_x"], row["hist_y"]),
        ),
        "",
        NEIGHBOURS_HEADER,
    ]
    for slot, name in SLOT_NAMES.items():
        if not slot_present(row, slot):
            continue
        cls = CLASS_WORDS.get(row.get(slot_column(slot, "class")) or "car", "Car").lower()
        lines.append(
            NEIGHBOUR_LINE.format(
                slot=name,
                cls=cls,
                speed=f2(row[slot_column(slot, "vx")] * KMH),
                dist=neighbour_distance(row, slot),
            )
        )
    return "\n".join(lines) + "\n"


def thought_text(row: dict[str, Any], intention: int) -> str:
    """LC-LLM's thought block (after "Thought:\\n"), from samllm's rule-based features (prompts.cot)."""
    from samllm.prompts.cot import AX_THRESHOLD, VY_THRESHOLD, _front_state, potential_behavior

    lines = []
    if abs(row["vy"]) > VY_THRESHOLD:
        lines.append(f"  - Notable features: vy = {f2(row['vy'] * KMH)}")
    if abs(row["ax"]) > AX_THRESHOLD:
        lines.append(f"  - Notable features: ax = {f2(row['ax'] * KMH)}")
    lines.append(f"  - Notable feature: Ahead is {_front_state(row, 'ahead')}.")
    pos = row.get("lane_position")
    if pos not in ("leftmost", "only"):
        lines.append(f"  - Notable feature: Left front is {_front_state(row, 'left_front')}.")
    if pos not in ("rightmost", "only"):
        lines.append(f"  - Notable feature: Right front is {_front_state(row, 'right_front')}.")
    if pos in ("leftmost", "rightmost"):
        lines.append(f"  - Notable feature: {pos} lane")
    lines.append(f"  - Potential behavior: {potential_behavior(row, intention)}.")
    return "\n".join(lines)


def answer_text(row: dict[str, Any], intention: int) -> str:
    """LC-LLM's assistant text: thought, intention and the 4-point trajectory (ans4_x/ans4_y)."""
    return (
        "Thought:\n" + thought_text(row, intention) + "\nFinal Answer:\n"
        f'  - Intention: "{intention}: {INTENTION_LABELS[intention]}"\n'
        f'  - Trajectory: "{points(row["ans4_x"], row["ans4_y"])}"'
    )


def record_text(row: dict[str, Any]) -> str:
    """One whole LC-LLM training record (`{"text": ...}` of its released JSON): system, scene, answer."""
    return (
        RECORD_START
        + SYSTEM_TEXT
        + SYS_END
        + scene_text(row)
        + INST_END
        + " "
        + answer_text(row, int(row["intention"]))
        + RECORD_END
    )
