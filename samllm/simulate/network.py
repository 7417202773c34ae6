"""Road geometry of a simulated recording: the SUMO network and the highD image frame it maps to.

SUMO frame: right-handed, metres, y up. Edge "E" (highD drivingDirection 2) drives towards +x on the
lower carriageway, edge "W" (drivingDirection 1) towards -x on the upper one; the median is centred on
y = 0. highD image frame: same x shifted so the visible window starts at 0, y pointing down:
y_image = y0 - y_sumo, with y0 chosen so the top marking sits at `TOP_MARKING` m like in highD.
"""

from __future__ import annotations

import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from samllm.errors import SamllmError
from samllm.extras import install_hint
from samllm.simulate.config import SimConfig

TOP_MARKING = 8.5  # m: image y of the upper carriageway's outer marking (highD has 8.51 in recording 01)
EDGE_EAST, EDGE_WEST = "E", "W"
DIRECTION_OF_EDGE = {EDGE_WEST: 1, EDGE_EAST: 2}
BOTTLENECK_SUFFIX = "b"  # "Eb", "Wb": the slow stretch after the window (SimConfig.bottleneck_speed)


@dataclass(frozen=True)
class Geometry:
    """Marking positions and the SUMO -> highD image transform of one simulated road.

    Attributes:
        upper_markings, lower_markings: image y (m, down) of the markings, top to bottom, as highD writes
            them in recordingMeta (upper = direction 1, lower = direction 2).
        y0: image y = y0 - SUMO y.
        x0: image x = SUMO x - x0 (the window start).
        window: visible length (m); visible boxes have 0 <= x and x + length <= window.
    """

    upper_markings: tuple[float, ...]
    lower_markings: tuple[float, ...]
    y0: float
    x0: float
    window: float

    def lane_id(self, direction: np.ndarray, y_centre_image: np.ndarray) -> np.ndarray:
        """highD laneId of box centres (image y, m): lane areas between markings counted from the top.

        A centre exactly on a marking counts to the lane above it (smaller image y), the same rule the
        converter applies in the map frame (a point on a marking belongs to the lane on its +y side).
        """
        n = len(self.upper_markings) - 1
        upper = np.searchsorted(
            np.asarray(self.upper_markings), y_centre_image, side="left"
        )  # 1 .. n+1 inside
        lower = np.searchsorted(np.asarray(self.lower_markings), y_centre_image, side="left")
        # Upper: area k between marking k-1 and k is laneId k+1; lower carriageway starts after the median.
        return np.where(direction == 1, upper + 1, lower + n + 2).astype(np.int16)


def geometry(cfg: SimConfig) -> Geometry:
    """Markings and transform of the road described by `cfg` (values rounded to cm, exact in decimal)."""
    n, w, m = cfg.lanes, cfg.lane_width, cfg.median
    y0 = TOP_MARKING + m / 2 + n * w
    upper_sumo = [m / 2 + (n - k) * w for k in range(n + 1)]  # top to bottom in the image
    lower_sumo = [-m / 2 - k * w for k in range(n + 1)]
    return Geometry(
        upper_markings=tuple(round(y0 - v, 2) for v in upper_sumo),
        lower_markings=tuple(round(y0 - v, 2) for v in lower_sumo),
        y0=y0,
        x0=cfg.window_start,
        window=cfg.window,
    )


def edges_of(edge: str, cfg: SimConfig) -> list[str]:
    """The edges a vehicle entering on `edge` ("E" or "W") drives: that edge, then its slow stretch
    ("Eb" / "Wb") when `cfg.bottleneck_speed` is set. Vehicle ids keep the entry edge's prefix."""
    return [edge, edge + BOTTLENECK_SUFFIX] if cfg.bottleneck_start is not None else [edge]


def write_network(cfg: SimConfig, workdir: Path) -> Path:
    """Write the plain-XML road and build `workdir/road.net.xml` with netconvert.

    Trucks are kept out of the leftmost lane (SUMO lane index n-1) of carriageways with 3 or 4 lanes.
    With `cfg.bottleneck_speed`, each carriageway is two edges: the normal one up to `BOTTLENECK_OFFSET` m
    past the window, then a slow stretch to the end (same lanes, limit `bottleneck_speed`); without it,
    the network is exactly the one-edge road of before.

    Raises:
        SamllmError: netconvert is missing or fails.
    """
    nodes, edges = _plain_xml(cfg)
    (workdir / "road.nod.xml").write_text(nodes, encoding="utf-8")
    (workdir / "road.edg.xml").write_text(edges, encoding="utf-8")
    net = workdir / "road.net.xml"
    cmd = [
        _sumo_binary("netconvert"),
        "--node-files",
        str(workdir / "road.nod.xml"),
        "--edge-files",
        str(workdir / "road.edg.xml"),
        "--output-file",
        str(net),
        "--no-turnarounds",
        "true",
        "--no-internal-links",
        "true",
        "--offset.disable-normalization",
        "true",
        "--default.lanewidth",
        str(cfg.lane_width),
        "--no-warnings",
        "true",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SamllmError(f"netconvert failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
    return net


def _plain_xml(cfg: SimConfig) -> tuple[str, str]:
    """(nodes, edges) of the road in SUMO's plain XML (m, m/s)."""
    n, w, m, length = cfg.lanes, cfg.lane_width, cfg.median, cfg.road_length
    yc = m / 2 + n * w / 2  # carriageway centre line offset from the median's centre
    # Germany: trucks keep out of the leftmost lane from 3 lanes per carriageway on; on 2 they may overtake.
    lane_rule = f'    <lane index="{n - 1}" disallow="truck"/>\n' if n >= 3 else ""

    def edge(eid: str, a: str, b: str, speed: float) -> str:
        return (
            f'  <edge id="{eid}" from="{a}" to="{b}" numLanes="{n}" speed="{speed:.4f}" width="{w}" '
            f'spreadType="center">\n{lane_rule}  </edge>\n'
        )

    xb = cfg.bottleneck_start
    if xb is None:
        nodes = (
            "<nodes>\n"
            f'  <node id="e0" x="0" y="{-yc}"/>\n  <node id="e1" x="{length}" y="{-yc}"/>\n'
            f'  <node id="w0" x="{length}" y="{yc}"/>\n  <node id="w1" x="0" y="{yc}"/>\n'
            "</nodes>\n"
        )
        edges = (
            "<edges>\n"
            + edge(EDGE_EAST, "e0", "e1", cfg.speed_limit)
            + edge(EDGE_WEST, "w0", "w1", cfg.speed_limit)
            + "</edges>\n"
        )
        return nodes, edges
    # The westbound slow stretch mirrors the eastbound one: it starts as far past the window's end
    # (its low-x side) as the eastbound one does past the high-x side.
    nodes = (
        "<nodes>\n"
        f'  <node id="e0" x="0" y="{-yc}"/>\n  <node id="eb" x="{xb}" y="{-yc}"/>\n'
        f'  <node id="e1" x="{length}" y="{-yc}"/>\n'
        f'  <node id="w0" x="{length}" y="{yc}"/>\n  <node id="wb" x="{length - xb}" y="{yc}"/>\n'
        f'  <node id="w1" x="0" y="{yc}"/>\n'
        "</nodes>\n"
    )
    slow = cfg.bottleneck_speed
    edges = (
        "<edges>\n"
        + edge(EDGE_EAST, "e0", "eb", cfg.speed_limit)
        + edge(EDGE_EAST + BOTTLENECK_SUFFIX, "eb", "e1", slow)
        + edge(EDGE_WEST, "w0", "wb", cfg.speed_limit)
        + edge(EDGE_WEST + BOTTLENECK_SUFFIX, "wb", "w1", slow)
        + "</edges>\n"
    )
    return nodes, edges


def _sumo_binary(name: str) -> str:
    try:
        import sumo  # the eclipse-sumo wheel (extra "sim")
    except ImportError:
        raise SamllmError(
            "SUMO is not installed (eclipse-sumo, libsumo, sumolib): " + install_hint("sim")
        ) from None
    path = Path(sumo.SUMO_HOME) / "bin" / name
    if not path.is_file():
        raise SamllmError(f"{name} not found in the eclipse-sumo install ({path})")
    return str(path)
