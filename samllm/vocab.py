"""The words samllm's layers share, spelled once: intentions, SAM parameter names, frames.

Times (history, gap, horizon, answer and evaluation times) are in samllm.timegrid; answer formats in
samllm.prompts.render.
"""

from __future__ import annotations

from enum import IntEnum


class Intention(IntEnum):
    """A lane-change intention, as the paper's classes: 0 keep lane, 1 left, 2 right lane change."""

    KEEP = 0
    LEFT = 1
    RIGHT = 2

    @property
    def key(self) -> str:
        """The short name used in reports and JSON ("keep", "left", "right")."""
        return self.name.lower()

    @property
    def label(self) -> str:
        """The label answers write ("Keep lane", "Left lane change", "Right lane change")."""
        return LABELS[self]


#: Class names in class order, as reports and JSON spell them.
INTENTION_NAMES: tuple[str, ...] = tuple(i.key for i in Intention)
#: The labels of answer texts (samllm's and LC-LLM's wording agree).
LABELS: dict[int, str] = {0: "Keep lane", 1: "Left lane change", 2: "Right lane change"}

#: The Sinusoidal Acceleration Model's parameters, in the order answers write them: lateral displacement
#: W (m, + left), duration D (s), lateral speed v0 (m/s), longitudinal speed change dvx (m/s).
SAM_PARAMS: tuple[str, ...] = ("W", "D", "v0", "dvx")

#: Frames: the map frame of recordings (x along the road, y to the left, metres) and the target frame of
#: predictions (origin at the target at the reference time, x along its heading, +y to its left).
MAP_FRAME = "map"
TARGET_FRAME = "target"
