"""`samllm simulate OUTDIR`."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("simulate")
@click.argument("outdir", type=click.Path(path_type=Path, file_okay=False))
@click.option("--recording-id", type=int, default=1, show_default=True, help="highD recording number (file prefix XX).")
@click.option("--minutes", type=float, default=15.0, show_default=True, help="Recorded minutes (after the warm-up).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the demand and of SUMO.")
@click.option("--lanes", type=click.Choice(["2", "3"]), default="3", show_default=True, help="Lanes per direction.")
@click.option("--lane-width", type=float, default=3.75, show_default=True, help="Lane width (m).")
@click.option("--flow", type=float, default=2400.0, show_default=True, help="Vehicles per hour per direction.")
@click.option("--truck-share", type=float, default=0.2, show_default=True, help="Share of trucks (0-1).")
@click.option("--window", type=float, default=420.0, show_default=True, help="Visible stretch (m), centred on the road.")
@click.option("--road-length", type=float, default=3000.0, show_default=True, help="Simulated road length (m).")
@click.option("--warmup", type=float, default=300.0, show_default=True, help="Simulated seconds before frame 1.")
@click.option("--gzip", "compress", is_flag=True, help="Write XX_*.csv.gz instead of XX_*.csv.")
@click.option("--keep-workdir", type=click.Path(path_type=Path, file_okay=False), default=None,
              help="Keep SUMO's network and routes files in this folder.")  # fmt: skip
def simulate(outdir: Path, recording_id: int, minutes: float, seed: int, lanes: str, lane_width: float, flow: float,
             truck_share: float, window: float, road_length: float, warmup: float, compress: bool,
             keep_workdir: Path | None) -> None:  # fmt: skip
    """Simulate highway traffic with Eclipse SUMO and write one highD-format recording into OUTDIR.

    Writes XX_tracks.csv, XX_tracksMeta.csv, XX_recordingMeta.csv (and XX_simulation.json with the
    settings). The same options and seed give the same files, byte for byte. Needs the `sim` extra
    (pip install 'samllm[sim]'); a 15-minute recording takes about 2-3 CPU-minutes.
    """
    from samllm.simulate import SimConfig
    from samllm.simulate import simulate as run_simulation

    cfg = SimConfig(recording_id=recording_id, minutes=minutes, seed=seed, lanes=int(lanes), lane_width=lane_width,
                    flow=flow, truck_share=truck_share, window=window, road_length=road_length, warmup=warmup)  # fmt: skip
    result = run_simulation(outdir, cfg, compress=compress, keep_workdir=keep_workdir)
    click.echo(
        f"{result.prefix}: {result.num_vehicles} vehicles, {result.num_lane_changes} lane changes, "
        f"{result.collisions} collisions, {result.cpu_seconds:.0f} CPU-s"
    )
