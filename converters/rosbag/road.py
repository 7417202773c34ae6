"""Lanes for a bag: read from a small road description file, or inferred from the tracks.

Road description (YAML or JSON; map frame, metres)::

    road:                      # optional
      heading_deg: 0.0         # direction of the road's +x axis in the bag's fixed frame (default 0)
      origin: [0.0, 0.0]       # a point of the road's reference line (default 0, 0)
      x_range: [0.0, 420.0]    # extent of the markings along the road (default: the tracks' extent)
    carriageways:
      - id: 1                  # carriageway id (agents.driving_direction)
        travel_direction: -1   # +1: traffic drives towards the road's +x, -1: towards -x
        markings: [-19.76, -16.01, -12.26, -8.51]   # lateral offsets (road y) of its lane markings
      - id: 2
        travel_direction: 1
        markings: [-34.51, -30.76, -27.01, -23.26]

Straight roads only, to start with. When the road's heading or origin is not zero, the recording is
expressed in the road frame (x along the road) so that lanes run along map x as the unified schema wants;
the transform is kept in the recording's extra metadata ("rosbag.road_frame").

Without a file the lanes are inferred: the road direction from the speed-weighted mean direction of travel
(modulo 180 degrees), the carriageways from the sign of each agent's mean velocity along the road
(1 = towards -x, 2 = towards +x, as in highD), and per carriageway the lane centres as the peaks of the
histogram of lateral positions (peaks at least 2.5 m apart); markings lie midway between adjacent centres
and half a lane width outside the outer ones (3.5 m lanes when a carriageway shows one lane).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from samllm.errors import SourceError, SourceNotFound

DEFAULT_LANE_WIDTH = 3.5  # m, for a carriageway with a single observed lane
MIN_LANE_SPACING = 2.5  # m, closer histogram peaks are one lane
BIN = 0.1  # m, histogram bin of lateral positions


@dataclass
class Carriageway:
    id: int
    travel_direction: int
    markings: list[float]


@dataclass
class Road:
    """A straight road: its frame in the bag's fixed frame and its carriageways."""

    heading: float  # rad
    origin: tuple[float, float]
    x_range: tuple[float, float] | None
    carriageways: list[Carriageway]
    inferred: bool

    @property
    def is_identity(self) -> bool:
        return self.heading == 0.0 and self.origin == (0.0, 0.0)


def read_road(path: str | Path) -> Road:
    """Read a road description file (YAML or JSON, see the module docstring).

    Raises:
        SourceError: unreadable file, bad syntax, or a field that is missing or wrong (named).
    """
    p = Path(path)
    data = _load_mapping(p)
    road = data.get("road") or {}
    if not isinstance(road, dict):
        raise SourceError("'road' must be a mapping", p, column="road")
    heading = np.deg2rad(_number(road.get("heading_deg", 0.0), p, "road.heading_deg"))
    origin = road.get("origin", [0.0, 0.0])
    if not (isinstance(origin, list) and len(origin) == 2):
        raise SourceError("'road.origin' must be [x, y] in metres", p, column="road.origin")
    origin_t = (_number(origin[0], p, "road.origin"), _number(origin[1], p, "road.origin"))
    xr = road.get("x_range")
    x_range = None
    if xr is not None:
        if not (isinstance(xr, list) and len(xr) == 2):
            raise SourceError("'road.x_range' must be [x_min, x_max] in metres", p, column="road.x_range")
        x_range = (_number(xr[0], p, "road.x_range"), _number(xr[1], p, "road.x_range"))
        if not x_range[1] > x_range[0]:
            raise SourceError("'road.x_range' must be increasing", p, column="road.x_range")
    cws = data.get("carriageways")
    if not isinstance(cws, list) or not cws:
        raise SourceError("'carriageways' must be a non-empty list", p, column="carriageways")
    out = [_carriageway(cw, p, f"carriageways[{i}]") for i, cw in enumerate(cws)]
    if len({c.id for c in out}) != len(out):
        raise SourceError("carriageway ids must be unique", p, column="carriageways")
    return Road(float(heading), origin_t, x_range, out, inferred=False)


def _load_mapping(p: Path) -> dict:
    """The file's top-level mapping, parsed as JSON (`.json`) or YAML (anything else)."""
    if not p.is_file():
        raise SourceNotFound("lanes file not found", p)
    if p.stat().st_size > 16 << 20:
        raise SourceError("larger than 16 MiB: not a lanes file", p)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise SourceError(f"not UTF-8 text (byte {exc.start})", p) from None
    try:
        if p.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            from ruamel.yaml import YAML

            data = YAML(typ="safe").load(text)
    except Exception as exc:  # json.JSONDecodeError or a ruamel YAMLError
        line = getattr(exc, "lineno", None) or getattr(getattr(exc, "problem_mark", None), "line", None)
        raise SourceError(
            f"not valid {'JSON' if p.suffix.lower() == '.json' else 'YAML'}: {exc}", p, line=line
        ) from None
    if not isinstance(data, dict):
        raise SourceError("expected a mapping with a 'carriageways' list", p)
    return data


def _carriageway(cw: object, p: Path, where: str) -> Carriageway:
    """One `carriageways` entry: id 1..127, travel_direction +1/-1, at least two distinct markings (m)."""
    if not isinstance(cw, dict):
        raise SourceError("each carriageway must be a mapping", p, column=where)
    for name in ("id", "travel_direction", "markings"):
        if name not in cw:
            raise SourceError(f"missing field {name!r}", p, column=where)
    cid = cw["id"]
    if not isinstance(cid, int) or not 0 < cid < 128:
        raise SourceError("'id' must be an integer 1..127", p, column=f"{where}.id")
    td = cw["travel_direction"]
    if td not in (1, -1):
        raise SourceError("'travel_direction' must be 1 or -1", p, column=f"{where}.travel_direction")
    marks = cw["markings"]
    if not isinstance(marks, list) or len(marks) < 2:
        raise SourceError("'markings' must list at least two offsets (m)", p, column=f"{where}.markings")
    vals = sorted(_number(m, p, f"{where}.markings") for m in marks)
    if any(b - a <= 0 for a, b in zip(vals, vals[1:], strict=False)):
        raise SourceError("'markings' must be distinct", p, column=f"{where}.markings")
    return Carriageway(cid, td, vals)


def _number(v: object, p: Path, field: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
        raise SourceError(f"{v!r} is not a finite number", p, column=field)
    return float(v)


def road_heading(vx: np.ndarray, vy: np.ndarray) -> float:
    """Direction of travel (rad, modulo pi, in (-pi/2, pi/2]) from velocities, weighted by speed."""
    speed = np.hypot(vx, vy)
    moving = speed > 0.5
    if not moving.any():
        return 0.0
    phi = np.arctan2(vy[moving], vx[moving])
    w = speed[moving]
    return float(0.5 * np.arctan2(np.sum(w * np.sin(2 * phi)), np.sum(w * np.cos(2 * phi))))


def infer_carriageway_markings(y: np.ndarray) -> list[float]:
    """Lane-marking offsets of one carriageway from the lateral positions (m) of its states."""
    y = y[np.isfinite(y)]
    if len(y) == 0:
        return [-DEFAULT_LANE_WIDTH / 2, DEFAULT_LANE_WIDTH / 2]
    lo, hi = np.percentile(y, 0.5) - 2.0, np.percentile(y, 99.5) + 2.0
    edges = np.arange(lo, hi + BIN, BIN)
    hist, _ = np.histogram(y, edges)
    kx = np.arange(-15, 16) * BIN
    kernel = np.exp(-0.5 * (kx / 0.4) ** 2)
    smooth = np.convolve(hist, kernel, mode="same")
    centres_bins = (edges[:-1] + edges[1:]) / 2
    peak = (
        (smooth > np.r_[-1, smooth[:-1]]) & (smooth >= np.r_[smooth[1:], -1]) & (smooth >= 0.1 * smooth.max())
    )
    cand = sorted(np.flatnonzero(peak), key=lambda i: -smooth[i])
    chosen: list[float] = []
    for i in cand:
        c = centres_bins[i]
        if all(abs(c - o) >= MIN_LANE_SPACING for o in chosen):
            chosen.append(c)
    # Refine each peak to the mean of the positions near it.
    centres = []
    for c in sorted(chosen):
        near = y[np.abs(y - c) < 0.5]
        centres.append(float(near.mean()) if len(near) else float(c))
    if len(centres) == 1:
        return [centres[0] - DEFAULT_LANE_WIDTH / 2, centres[0] + DEFAULT_LANE_WIDTH / 2]
    mids = [(a + b) / 2 for a, b in zip(centres, centres[1:], strict=False)]
    return [centres[0] - (mids[0] - centres[0])] + mids + [centres[-1] + (centres[-1] - mids[-1])]
