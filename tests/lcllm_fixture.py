"""Hand-written scenes in LC-LLM's released format (shape: ../shared/reference/lc-llm.md), every number
typed here, none taken from any dataset. SCENES are whole records; EXPECTED what each must parse into."""

from __future__ import annotations

import json
from pathlib import Path

SYSTEM = (
    "Role: You are an expert driving prediction model of an autonomous driving system, that can predict the "
    "future driving intention and future 4-second driving trajectory for a given target vehicle, avoiding "
    "collision with other vehicles and obstacles on the road.\nContext: \n- Coordinates: Y-axis is "
    "perpendicular, and X-axis is parallel to the direction target vehicle is facing. target vehicle's "
    "current position is (0,0). Positive values on the y-axis represent the left side of the target "
    "vehicle, and negative values on the y-axis represent the right side of the vehicle.\nOutput: \n"
    "- Thought:\n  - Notable features\n  - Potential behaviors\n- Final Answer:\n  - Intention:\n"
    "  - 0: Keep lane; 1: Left lane change; 2: Right lane change. The final answer should be one of the "
    "three modes.\n  - Trajectory (MOST IMPORTANT): 4 points, one every 1 second\n"
    "  - [(x1,y1), (x2,y2), (x3,y3), (x4,y4)]"
)

LEFT = (
    "The target vehicle is driving on a three-lane highway, located at the middle lane.\n"
    "The information of target vehicle is as follow:\n"
    "  - Velocity(km/h): vx=90.00, vy=2.52\n"
    "  - Accelaration: ax=1.80, ay=-1.80\n"
    "  - Type: Car, with width of 1.90 m and length of 4.60 m\n"
    "  - Historical position of the last 2 seconds (One point every 0.4s): [(-50.00,-0.60), (-40.00,-0.45), "
    "(-30.00,-0.32), (-20.00,-0.20), (-10.00,-0.09), (0.0,0.0)]\n"
    "\n"
    "The information of its surrounding vehicles (with a range of 200m) are listed as follow:\n"
    "  - Front side: a truck traveling at 82.80 km/h of X-axis, with a distance of 21 m.\n"
    "  - Back side: a car traveling at 95.40 km/h of X-axis, with a distance of 35 m.\n"
    "  - Left front: a car traveling at 118.80 km/h of X-axis, with a distance of 64 m.\n"
    "  - Left side: a car traveling at 104.40 km/h of X-axis, with a distance of 3 m.\n"
    "  - Right rear: a truck traveling at 79.20 km/h of X-axis, with a distance of 110 m.\n"
)
LEFT_ANSWER = (
    "Thought:\n  - Notable features: vy = 2.52\n  - Notable feature: Ahead is block.\n"
    "  - Notable feature: Left front is free.\n  - Notable feature: Right front is free.\n"
    "  - Potential behavior: Change to the left lane for overtaking.\nFinal Answer:\n"
    '  - Intention: "1: Left lane change"\n'
    '  - Trajectory: "[(25.10,0.82), (50.35,1.95), (75.70,2.95), (101.12,3.41)]"'
)
RIGHT = (
    "The target vehicle is driving on a four-lane highway, located at the middle lane.\n"
    "The information of target vehicle is as follow:\n"
    "  - Velocity(km/h): vx=126.00, vy=-0.36\n"
    "  - Accelaration: ax=-0.72, ay=0.72\n"
    "  - Type: Truck, with width of 2.50 m and length of 16.20 m\n"
    "  - Historical position of the last 2 seconds (One point every 0.4s): [(-70.14,0.05), (-56.08,0.06), "
    "(-42.05,0.03), (-28.02,-0.00), (-14.01,-0.02), (0.0,0.0)]\n"
    "\n"
    "The information of its surrounding vehicles (with a range of 200m) are listed as follow:\n"
    "  - Right side: a car traveling at 122.40 km/h of X-axis, with a distance of 6 m.\n"
)
RIGHT_ANSWER = (
    "Thought:\n  - Notable feature: Ahead is free.\n  - Notable feature: Left front is free.\n"
    "  - Notable feature: Right front is free.\n  - Potential behavior: Change right to the slow lane.\n"
    "Final Answer:\n"
    '  - Intention: "2: Right lane change"\n'
    '  - Trajectory: "[(34.95,-0.21), (69.80,-0.98), (104.52,-2.20), (139.10,-3.05)]"'
)
KEEP = (
    "The target vehicle is driving on a two-lane highway, located at the rightmost lane.\n"
    "The information of target vehicle is as follow:\n"
    "  - Velocity(km/h): vx=100.80, vy=-0.00\n"
    "  - Accelaration: ax=0.00, ay=0.00\n"
    "  - Type: Car, with width of 1.80 m and length of 4.20 m\n"
    "  - Historical position of the last 2 seconds (One point every 0.4s): [(-56.00,0.10), (-44.80,-0.08), "
    "(-33.60,0.12), (-22.40,-0.05), (-11.20,0.07), (0.0,0.0)]\n"
    "\n"
    "The information of its surrounding vehicles (with a range of 200m) are listed as follow:\n"
)
KEEP_ANSWER = (
    "Thought:\n  - Notable feature: Ahead is free.\n  - Notable feature: Left front is free.\n"
    "  - Notable feature: rightmost lane\n  - Potential behavior: Normal Keep lane.\nFinal Answer:\n"
    '  - Intention: "0: Keep lane"\n'
    '  - Trajectory: "[(28.00,0.01), (56.00,-0.02), (84.00,0.03), (112.00,0.00)]"'
)
SCENES = [LEFT, RIGHT, KEEP]
ANSWERS = [LEFT_ANSWER, RIGHT_ANSWER, KEEP_ANSWER]


def record(scene: str, answer: str) -> str:
    return "<s>[INST] <<SYS>>" + SYSTEM + "\n<</SYS>>\n\n" + scene + " [/INST] " + answer + "\n </s>"


RECORDS = [record(s, a) for s, a in zip(SCENES, ANSWERS, strict=True)]

#: What the importer must read (SI units: km/h / 3.6, LC-LLM's ax in km/h per s / 3.6).
EXPECTED = [
    {
        "intention": 1,
        "num_lanes": 3,
        "lane_position": "middle",
        "lane_id": 2,
        "class": "car",
        "width": 1.9,
        "length": 4.6,
        "vx": 25.0,
        "vy": 0.7,
        "ax": 0.5,
        "ay": None,
        "hist_x": [-50.0, -40.0, -30.0, -20.0, -10.0, 0.0],
        "hist_y": [-0.6, -0.45, -0.32, -0.2, -0.09, 0.0],
        "nb": {
            "ahead": ("truck", 23.0, 21, 21),
            "behind": ("car", 26.5, 35, -35),
            "left_front": ("car", 33.0, 64, 64),
            "left": ("car", 29.0, 3, None),
            "right_rear": ("truck", 22.0, 110, -110),
        },
        "ans4_x": [25.1, 50.35, 75.7, 101.12],
        "ans4_y": [0.82, 1.95, 2.95, 3.41],
    },
    {
        "intention": 2,
        "num_lanes": 4,
        "lane_position": "middle",
        "lane_id": None,
        "class": "truck",
        "width": 2.5,
        "length": 16.2,
        "vx": 35.0,
        "vy": -0.1,
        "ax": -0.2,
        "ay": None,
        "hist_x": [-70.14, -56.08, -42.05, -28.02, -14.01, 0.0],
        "hist_y": [0.05, 0.06, 0.03, -0.0, -0.02, 0.0],
        "nb": {"right": ("car", 34.0, 6, None)},
        "ans4_x": [34.95, 69.8, 104.52, 139.1],
        "ans4_y": [-0.21, -0.98, -2.2, -3.05],
    },
    {
        "intention": 0,
        "num_lanes": 2,
        "lane_position": "rightmost",
        "lane_id": 1,
        "class": "car",
        "width": 1.8,
        "length": 4.2,
        "vx": 28.0,
        "vy": -0.0,
        "ax": 0.0,
        "ay": 0.0,
        "hist_x": [-56.0, -44.8, -33.6, -22.4, -11.2, 0.0],
        "hist_y": [0.1, -0.08, 0.12, -0.05, 0.07, 0.0],
        "nb": {},
        "ans4_x": [28.0, 56.0, 84.0, 112.0],
        "ans4_y": [0.01, -0.02, 0.03, 0.0],
    },
]


def write_json(path: Path, records: list[str] | None = None, lines: bool = False) -> Path:
    """The records as LC-LLM ships them (a JSON array of {"text"}), or as JSON lines."""
    records = RECORDS if records is None else records
    path.parent.mkdir(parents=True, exist_ok=True)
    if lines:
        path.write_text("".join(json.dumps({"text": r}) + "\n" for r in records), encoding="utf-8")
    else:
        path.write_text(json.dumps([{"text": r} for r in records], indent=4) + "\n", encoding="utf-8")
    return path


# DRIV-EX's re-release (layout: ../shared/reference/lc-llm.md): the same hand-written scenes in its lightly
# corrected wording, as Llama-3 chat records inside {"val": [{"data_id", "goal_label", "scenario"}]}.
DRIVEX_WORDING = [
    ("located at the middle lane", "in the middle lane"),
    ("located at the rightmost lane", "in the right lane"),
    (
        "The information of target vehicle is as follow:",
        "The information about the target vehicle is as follows:",
    ),
    ("Velocity(km/h)", "Velocity (km/h)"),
    ("Accelaration", "Acceleration"),
    ("Type: Car", "Type: car"),
    ("Type: Truck", "Type: truck"),
    (
        "The information of its surrounding vehicles (with a range of 200m) are listed as follow:",
        "The information about its surrounding vehicles (within a range of 200 m) is listed as follows:",
    ),
]
#: data_id of each scene, and a goal_label (DRIV-EX's counterfactual target) that is never the truth.
DRIVEX_IDS = [(412, 0), (7, 1), (90031, 2)]


def drivex_scene(scene: str) -> str:
    for old, new in DRIVEX_WORDING:
        scene = scene.replace(old, new)
    return scene


def drivex_record(scene: str, answer: str) -> str:
    def turn(role: str, body: str) -> str:
        return f"<|start_header_id|>{role}<|end_header_id|>\n\n{body}<|eot_id|>"

    return (
        "<|begin_of_text|>"
        + turn("system", SYSTEM.removeprefix("Role: ") + "\n")
        + turn("user", drivex_scene(scene))
        + turn("assistant", " " + answer + "\n")
    )


def write_drivex(path: Path, items: list[dict] | None = None) -> Path:
    """The scenes as DRIV-EX ships them: {"val": [{"data_id", "goal_label", "scenario"}, ...]}."""
    if items is None:
        items = [
            {"data_id": i, "goal_label": g, "scenario": drivex_record(s, a)}
            for (i, g), s, a in zip(DRIVEX_IDS, SCENES, ANSWERS, strict=True)
        ]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"val": items}, indent=4) + "\n", encoding="utf-8")
    return path
