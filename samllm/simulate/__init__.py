"""Simulated highway recordings in highD format, from Eclipse SUMO (extra `sim`).

`simulate(outdir, SimConfig(...))` builds a straight two-carriageway road, drives seeded random traffic
through it with SUMO's sublane model and writes the visible window as the three highD CSV files. Same
config (seed included), same files, byte for byte. See `samllm.simulate.to_highd` for what is done to
SUMO's output and `samllm.simulate.neighbours` for the neighbour and headway definitions. The defaults
are the reference settings; `samllm.simulate.variety.varied_config` draws varied roads, demand, drivers
and tracking noise (`samllm.simulate.noise`) aimed at real highD / LC-LLM figures.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from samllm.simulate.config import SimConfig
from samllm.simulate.highd_files import write_highd

__all__ = ["SimConfig", "SimResult", "simulate"]


@dataclass(frozen=True)
class SimResult:
    """What `simulate` wrote and what it cost."""

    prefix: Path
    num_vehicles: int
    num_lane_changes: int
    collisions: int
    shared_lane_cuts: int
    cpu_seconds: float


def simulate(
    outdir: Path, cfg: SimConfig, compress: bool = False, keep_workdir: Path | None = None
) -> SimResult:
    """Simulate one recording and write it as highD CSV files into `outdir`.

    Args:
        outdir: destination folder (created); other recordings in it are left alone.
        cfg: all settings; `cfg.seed` fixes both the demand and SUMO's own random numbers.
        compress: write `.csv.gz` instead of `.csv`.
        keep_workdir: keep SUMO's network and routes files in this folder (default: a temporary one).

    Returns:
        The prefix `outdir/XX` and a summary.

    Raises:
        SamllmError: SUMO missing or failing, or invalid settings.
    """
    from samllm.simulate import demand, network, sumo_run, to_highd  # SUMO is imported only here

    cpu0 = time.process_time()
    with tempfile.TemporaryDirectory(prefix="samllm-sim-") as tmp:
        work = Path(keep_workdir) if keep_workdir else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        net = network.write_network(cfg, work)
        routes, types = demand.write_routes(cfg, work)
        raw = sumo_run.run(cfg, net, routes, work, types)
    tables = to_highd.build(raw, types, network.geometry(cfg), cfg)
    settings = {
        "generator": "samllm simulate",
        "sumo": sumo_run.sumo_version(),
        "config": cfg.as_dict(),
        "collisions": raw.collisions,
        **({"right_moves_boosted": raw.right_moves_boosted} if cfg.right_boost else {}),
        "shared_lane_cuts": tables.shared_lane_cuts,
    }
    rid = f"{cfg.recording_id:02d}"
    extra = {f"{rid}_simulation.json": (json.dumps(settings, indent=2, sort_keys=True) + "\n").encode()}
    prefix = write_highd(tables, outdir, cfg.recording_id, compress=compress, extra=extra)
    return SimResult(
        prefix=prefix,
        num_vehicles=int(len(tables.tracks_meta["id"])),
        num_lane_changes=int(tables.tracks_meta["numLaneChanges"].sum()),
        collisions=raw.collisions,
        shared_lane_cuts=tables.shared_lane_cuts,
        cpu_seconds=time.process_time() - cpu0,
    )
