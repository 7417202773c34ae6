"""The NGSIM trajectory file layout, spelled once: columns in file order, units, classes, locations.

NGSIM's vehicle trajectory data (FHWA, US-101 and I-80, public domain) comes as the original
whitespace-separated `.txt` files without a header (one file per location and 15-minute period) and as the
CSV export with a header (the same 18 columns, the combined export adding `Location`, `O_Zone`, `D_Zone`,
`Int_ID`, `Section_ID`, `Direction`, `Movement`). Conventions of the published column definitions:
`Local_Y` is the longitudinal position of the FRONT of the vehicle from the entry edge of the section, in
the direction of travel; `Local_X` the lateral position of the centre of its front from the left-most edge
of the section (increasing to the driver's right); feet, feet per second; 10 frames a second; `Lane_ID` 1
is the left-most (median) lane, increasing to the right. Read by `samllm.converters.ngsim_parse` and
`samllm.converters.ngsim`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: One foot in metres (exact, international foot).
FT = 0.3048
#: Frames a second; Frame_ID steps are 100 ms of Global_Time.
FRAME_RATE = 10.0
FRAME_MS = 100

#: The 18 columns, in file order: name -> (unit, integer column). Global_Time is ms since the Unix epoch.
COLUMNS: dict[str, tuple[str | None, bool]] = {
    "Vehicle_ID": (None, True),
    "Frame_ID": ("frame", True),
    "Total_Frames": ("frame", True),
    "Global_Time": ("ms", True),
    "Local_X": ("ft", False),
    "Local_Y": ("ft", False),
    "Global_X": ("ft", False),
    "Global_Y": ("ft", False),
    "v_Length": ("ft", False),
    "v_Width": ("ft", False),
    "v_Class": (None, True),
    "v_Vel": ("ft/s", False),
    "v_Acc": ("ft/s^2", False),
    "Lane_ID": (None, True),
    "Preceding": (None, True),
    "Following": (None, True),
    "Space_Headway": ("ft", False),
    "Time_Headway": ("s", False),
}
NAMES = tuple(COLUMNS)
#: Columns of the combined CSV export beyond the 18 (only `Location` is read).
EXTRA_COLUMNS = ("Location", "O_Zone", "D_Zone", "Int_ID", "Section_ID", "Direction", "Movement")
LOCATION_COLUMN = "Location"

#: The columns the reader keeps while streaming and the compact dtype each is held in (Total_Frames,
#: Global_X and Global_Y have no unified field; positions stay float64 so they convert to the cm).
KEPT: dict[str, np.dtype] = {
    "Vehicle_ID": np.dtype(np.int32),
    "Frame_ID": np.dtype(np.int32),
    "Global_Time": np.dtype(np.int64),
    "Local_X": np.dtype(np.float64),
    "Local_Y": np.dtype(np.float64),
    "v_Length": np.dtype(np.float32),
    "v_Width": np.dtype(np.float32),
    "v_Class": np.dtype(np.int16),
    "v_Vel": np.dtype(np.float32),
    "v_Acc": np.dtype(np.float32),
    "Lane_ID": np.dtype(np.int16),
    "Preceding": np.dtype(np.int32),
    "Following": np.dtype(np.int32),
    "Space_Headway": np.dtype(np.float32),
    "Time_Headway": np.dtype(np.float32),
}

#: Plausibility bounds of the kept columns (lo, hi), in the file's units; beyond them a value is garbage.
#: Lengths and widths must be positive (checked apart: a negative length names its line).
BOUNDS: dict[str, tuple[float, float]] = {
    "Vehicle_ID": (1, 2**31 - 1),
    "Frame_ID": (0, 2**31 - 1),
    "Global_Time": (0, 2**53),
    "Local_X": (-1e5, 1e5),
    "Local_Y": (-1e6, 1e6),
    "v_Length": (0, 300.0),
    "v_Width": (0, 60.0),
    "v_Class": (-(2**15), 2**15 - 1),
    "v_Vel": (-500.0, 500.0),
    "v_Acc": (-500.0, 500.0),
    "Lane_ID": (0, 2**15 - 1),
    "Preceding": (0, 2**31 - 1),
    "Following": (0, 2**31 - 1),
    "Space_Headway": (-1e6, 1e6),
    "Time_Headway": (-1e6, 1e6),
}
POSITIVE = ("v_Length", "v_Width")

#: v_Class codes and the unified class each names; any other code reads as "unknown" (counted, warned).
CLASSES = {1: "motorcycle", 2: "car", 3: "truck"}
UNKNOWN_CLASS = "unknown"
#: Preceding / Following: 0 = no vehicle. Time_Headway is 9999.99 when the vehicle stands still.
NO_VEHICLE = 0
NO_TIME_HEADWAY = 9999.0
#: Lane width (ft) assumed for the outer edges of a road with one lane.
DEFAULT_LANE_WIDTH_FT = 12.0
#: Periods of one location are 15 minutes long; Global_Time - Frame_ID * FRAME_MS (the period's clock
#: origin) moves by more than this between two periods (and by nothing within one).
PERIOD_SPLIT_MS = 60_000


@dataclass(frozen=True)
class Location:
    """A study site: its `Location` name, the lanes that are not mainline (source Lane_ID -> kind:
    auxiliary, on-ramp, off-ramp), the local time zone of its clock and the path names that identify it."""

    name: str
    not_mainline: dict[int, str] = field(default_factory=dict)
    timezone: str = "UTC"
    aliases: tuple[str, ...] = ()
    freeway: bool = True


LOCATIONS: dict[str, Location] = {
    "us-101": Location(
        "us-101",
        {6: "auxiliary", 7: "on-ramp", 8: "off-ramp"},
        "America/Los_Angeles",
        ("us-101", "us101", "us_101", "101"),
    ),
    "i-80": Location("i-80", {7: "on-ramp"}, "America/Los_Angeles", ("i-80", "i80", "i_80", "80")),
    "lankershim": Location("lankershim", {}, "America/Los_Angeles", ("lankershim",), freeway=False),
    "peachtree": Location("peachtree", {}, "America/New_York", ("peachtree",), freeway=False),
}

#: File names an NGSIM trajectory file may have (the first line decides).
SUFFIXES = (".txt", ".csv", ".txt.gz", ".csv.gz")


def location_named(text: str) -> Location | None:
    """The location a `Location` cell or a path part names (case-insensitive), or None."""
    key = text.strip().lower()
    for loc in LOCATIONS.values():
        if key == loc.name or key in loc.aliases:
            return loc
    return None


def header(columns: tuple[str, ...] = NAMES) -> str:
    """The CSV export's header line (no line end)."""
    return ",".join(columns)
