"""`samllm simulate OUTDIR`."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
from click.core import ParameterSource

if TYPE_CHECKING:
    from samllm.simulate import SimConfig

# Options that still apply with --varied (everything else is drawn by samllm.simulate.variety).
_WITH_VARIED = {
    "outdir",
    "recording_id",
    "seed",
    "minutes",
    "window",
    "road_length",
    "warmup",
    "compress",
    "keep_workdir",
    "varied",
    "right_speed_lat_factor",
    "right_accel_lat_factor",
}
_RANGE = click.Tuple([float, float])


@click.command("simulate")
@click.argument("outdir", type=click.Path(path_type=Path, file_okay=False))
@click.option(
    "--recording-id", type=int, default=1, show_default=True, help="highD recording number (file prefix XX)."
)
@click.option(
    "--minutes", type=float, default=15.0, show_default=True, help="Recorded minutes (after the warm-up)."
)
@click.option(
    "--seed",
    type=int,
    default=0,
    show_default=True,
    help="Seed of the demand and of SUMO (and of --varied's draws).",
)
@click.option(
    "--lanes", type=click.Choice(["2", "3", "4"]), default="3", show_default=True, help="Lanes per direction."
)
@click.option("--lane-width", type=float, default=3.75, show_default=True, help="Lane width (m).")
@click.option(
    "--median",
    type=float,
    default=3.0,
    show_default=True,
    help="Width of the median between the carriageways (m).",
)
@click.option(
    "--speed-limit",
    "speed_limit_kmh",
    type=float,
    default=130.0,
    show_default=True,
    help="Speed limit (km/h); car desired speeds are factors of it (--car-speed-mean). With a high "
    "--flow and a low limit (or --bottleneck-speed) traffic is slow and dense.",
)
@click.option(
    "--unlimited",
    is_flag=True,
    help="No speed limit: recordingMeta speedLimit -1 (as highD writes it); --speed-limit then only "
    "scales the desired speeds.",
)
@click.option(
    "--flow", type=float, default=2400.0, show_default=True, help="Vehicles per hour per direction."
)
@click.option("--truck-share", type=float, default=0.2, show_default=True, help="Share of trucks (0-1).")
@click.option(
    "--car-speed-mean",
    type=float,
    default=0.9,
    show_default=True,
    help="Mean desired-speed factor of cars on the limit (per vehicle N(mean, sd)).",
)
@click.option("--car-speed-sd", type=float, default=0.1, show_default=True, help="Its standard deviation.")
@click.option(
    "--car-speed-clip",
    type=_RANGE,
    default=(0.65, 1.2),
    show_default=True,
    metavar="MIN MAX",
    help="Bounds of the cars' desired-speed factor.",
)
@click.option(
    "--truck-speed",
    type=_RANGE,
    default=(22.0, 25.5),
    show_default=True,
    metavar="MIN MAX",
    help="Trucks' desired speed range (m/s, at most 27), uniform per vehicle.",
)
@click.option(
    "--car-max-speed-lat",
    type=_RANGE,
    default=(0.7, 1.2),
    show_default=True,
    metavar="MIN MAX",
    help="Cars' SL2015 maxSpeedLat range (m/s), one value per vehicle type: the lateral speed of a "
    "lane change (real highD/LC-LLM lane changes: vy median 0.54 m/s, 5-95 % -0.01-1.14).",
)
@click.option(
    "--truck-max-speed-lat",
    type=_RANGE,
    default=(0.7, 1.1),
    show_default=True,
    metavar="MIN MAX",
    help="Trucks' maxSpeedLat range (m/s).",
)
@click.option(
    "--car-accel-lat",
    type=_RANGE,
    default=(0.6, 1.2),
    show_default=True,
    metavar="MIN MAX",
    help="Cars' SL2015 lcAccelLat range (m/s^2): how fast the lateral speed builds up. Low values (0.15-0.5, "
    "as --varied draws) make lane changes start slowly, seconds after the decision's context appears.",
)
@click.option(
    "--truck-accel-lat",
    type=_RANGE,
    default=(0.5, 1.0),
    show_default=True,
    metavar="MIN MAX",
    help="Trucks' lcAccelLat range (m/s^2).",
)
@click.option(
    "--car-tau",
    type=_RANGE,
    default=(0.9, 1.5),
    show_default=True,
    metavar="MIN MAX",
    help="Cars' desired time headway range (s, IDM tau); lower = closer following.",
)
@click.option(
    "--truck-tau",
    type=_RANGE,
    default=(1.3, 2.0),
    show_default=True,
    metavar="MIN MAX",
    help="Trucks' desired time headway range (s).",
)
@click.option(
    "--lc-cooperative",
    type=_RANGE,
    default=None,
    metavar="MIN MAX",
    help="SL2015 lcCooperative range (0-1) per vehicle type: willingness to make room for others "
    "[default: not set, SUMO's 1.0].",
)
@click.option(
    "--lc-assertive",
    type=_RANGE,
    default=None,
    metavar="MIN MAX",
    help="SL2015 lcAssertive range (> 0) per vehicle type: required gaps are divided by it, so > 1 "
    "cuts into smaller gaps [default: not set, SUMO's 1.0].",
)
@click.option(
    "--car-lc-speed-gain",
    type=_RANGE,
    default=None,
    metavar="MIN MAX",
    help="Cars' SL2015 lcSpeedGain range per vehicle type: eagerness to change lanes for speed "
    "[default: not set, 0.5 for all].",
)
@click.option(
    "--truck-lc-speed-gain",
    type=_RANGE,
    default=None,
    metavar="MIN MAX",
    help="Trucks' lcSpeedGain range (higher: trucks overtake trucks more; 46 % of real LC-LLM "
    "lane-change targets are trucks) [default: not set, 0.5 for all].",
)
@click.option(
    "--bottleneck-speed",
    type=float,
    default=0.0,
    show_default=True,
    help="Speed limit (m/s) of a slow stretch from 100 m past the window to the road's end (0 = "
    "none); demand above its capacity backs a queue up into the window (congestion).",
)
@click.option(
    "--position-noise",
    type=float,
    default=0.0,
    show_default=True,
    help="Tracking noise (m, standard deviation) added to the written x and y, smooth and correlated "
    "in time, per vehicle (0 = none; real keep-lane lateral jitter is about ±0.15 m, 5-95 %).",
)
@click.option(
    "--noise-corr",
    "noise_corr_s",
    type=float,
    default=0.5,
    show_default=True,
    help="Correlation time of the tracking noise (s): its autocorrelation is 1/e at this lag.",
)
@click.option(
    "--right-speed-lat-factor",
    type=float,
    default=1.0,
    show_default=True,
    help="While a vehicle moves right, its maxSpeedLat is its type's times this (0.2-5; 1 = the same "
    "as to the left). Real right changes start later and then move faster than left ones. Applies "
    "with --varied too.",
)
@click.option(
    "--right-accel-lat-factor",
    type=float,
    default=1.0,
    show_default=True,
    help="While a vehicle moves right, its lcAccelLat is its type's times this (0.2-10; 1 = off): a "
    "right change then barely moves for its first ~0.1 m/s of lateral speed and builds up fast. "
    "Applies with --varied too.",
)
@click.option(
    "--window", type=float, default=420.0, show_default=True, help="Visible stretch (m), centred on the road."
)
@click.option(
    "--road-length", type=float, default=3000.0, show_default=True, help="Simulated road length (m)."
)
@click.option(
    "--warmup", type=float, default=300.0, show_default=True, help="Simulated seconds before frame 1."
)
@click.option(
    "--varied",
    is_flag=True,
    help="Draw the road, demand, drivers and noise from samllm.simulate.variety's ranges (seeded by "
    "--seed). Only --recording-id, --seed, --minutes, --window, --road-length, --warmup, --gzip "
    "and --keep-workdir apply on top; any other option is an error.",
)
@click.option("--gzip", "compress", is_flag=True, help="Write XX_*.csv.gz instead of XX_*.csv.")
@click.option(
    "--keep-workdir",
    type=click.Path(path_type=Path, file_okay=False),
    default=None,
    help="Keep SUMO's network and routes files in this folder.",
)
@click.pass_context
def simulate(
    ctx: click.Context,
    outdir: Path,
    recording_id: int,
    minutes: float,
    seed: int,
    lanes: str,
    lane_width: float,
    median: float,
    speed_limit_kmh: float,
    unlimited: bool,
    flow: float,
    truck_share: float,
    car_speed_mean: float,
    car_speed_sd: float,
    car_speed_clip: tuple[float, float],
    truck_speed: tuple[float, float],
    car_max_speed_lat: tuple[float, float],
    truck_max_speed_lat: tuple[float, float],
    car_accel_lat: tuple[float, float],
    truck_accel_lat: tuple[float, float],
    car_tau: tuple[float, float],
    truck_tau: tuple[float, float],
    lc_cooperative: tuple[float, float] | None,
    lc_assertive: tuple[float, float] | None,
    car_lc_speed_gain: tuple[float, float] | None,
    truck_lc_speed_gain: tuple[float, float] | None,
    bottleneck_speed: float,
    right_speed_lat_factor: float,
    right_accel_lat_factor: float,
    position_noise: float,
    noise_corr_s: float,
    window: float,
    road_length: float,
    warmup: float,
    varied: bool,
    compress: bool,
    keep_workdir: Path | None,
) -> None:
    """Simulate highway traffic with Eclipse SUMO and write one highD-format recording into OUTDIR.

    Writes XX_tracks.csv, XX_tracksMeta.csv, XX_recordingMeta.csv (and XX_simulation.json with the
    settings). The same options and seed give the same files, byte for byte; the defaults are the
    reference settings (3 lanes of 3.75 m, 130 km/h, no tracking noise). Needs the `sim` extra
    (pip install -e '.[sim]' in a checkout); a 15-minute recording takes about 2-3 CPU-minutes.
    """
    from samllm.simulate import simulate as run_simulation

    cfg = _varied_config(ctx) if varied else _config(ctx.params)
    result = run_simulation(outdir, cfg, compress=compress, keep_workdir=keep_workdir)
    click.echo(
        f"{result.prefix}: {result.num_vehicles} vehicles, {result.num_lane_changes} lane changes, "
        f"{result.collisions} collisions, {result.cpu_seconds:.0f} CPU-s"
    )


def _varied_config(ctx: click.Context) -> SimConfig:
    """The --varied draw for the command's seed; an option it would override, given, is a usage error."""
    from samllm.simulate.variety import describe, varied_config

    clash = sorted(
        p.opts[0]
        for p in ctx.command.params
        if p.name not in _WITH_VARIED
        and ctx.get_parameter_source(p.name) in (ParameterSource.COMMANDLINE, ParameterSource.ENVIRONMENT)
    )
    if clash:
        raise click.UsageError(f"--varied draws these settings itself: drop {', '.join(clash)}")
    p = ctx.params
    cfg = varied_config(
        p["recording_id"],
        p["seed"],
        minutes=p["minutes"],
        window=p["window"],
        road_length=p["road_length"],
        warmup=p["warmup"],
    )
    cfg = replace(
        cfg,
        right_speed_lat_factor=p["right_speed_lat_factor"],
        right_accel_lat_factor=p["right_accel_lat_factor"],
    )
    click.echo(f"varied settings (seed {p['seed']}): {describe(cfg)}")
    return cfg


def _config(p: dict[str, Any]) -> SimConfig:
    """The SimConfig of the command's options `p` (click's parameter values by name)."""
    from samllm.simulate import SimConfig
    from samllm.simulate.config import KMH

    return SimConfig(
        recording_id=p["recording_id"],
        minutes=p["minutes"],
        seed=p["seed"],
        lanes=int(p["lanes"]),
        lane_width=p["lane_width"],
        median=p["median"],
        flow=p["flow"],
        truck_share=p["truck_share"],
        window=p["window"],
        road_length=p["road_length"],
        speed_limit=p["speed_limit_kmh"] * KMH,
        warmup=p["warmup"],
        speed_limit_signed=not p["unlimited"],
        car_max_speed_lat=p["car_max_speed_lat"],
        truck_max_speed_lat=p["truck_max_speed_lat"],
        car_accel_lat=p["car_accel_lat"],
        truck_accel_lat=p["truck_accel_lat"],
        car_tau=p["car_tau"],
        truck_tau=p["truck_tau"],
        car_speed_mean=p["car_speed_mean"],
        car_speed_sd=p["car_speed_sd"],
        car_speed_clip=p["car_speed_clip"],
        truck_speed=p["truck_speed"],
        lc_cooperative=p["lc_cooperative"],
        lc_assertive=p["lc_assertive"],
        car_lc_speed_gain=p["car_lc_speed_gain"],
        truck_lc_speed_gain=p["truck_lc_speed_gain"],
        position_noise=p["position_noise"],
        noise_corr_s=p["noise_corr_s"],
        bottleneck_speed=p["bottleneck_speed"],
        right_speed_lat_factor=p["right_speed_lat_factor"],
        right_accel_lat_factor=p["right_accel_lat_factor"],
    )
