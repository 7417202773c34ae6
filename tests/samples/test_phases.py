"""Lane changes sampled at several phases before the boundary crossing (SampleConfig.lc_offsets)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from samllm import sam
from samllm.cli.main import main
from samllm.converters import highd
from samllm.errors import SamllmError
from samllm.replay.queries import strip_future
from samllm.samples.build import build_recording_samples
from samllm.samples.config import SampleConfig
from samllm.samples.events import detect_lane_changes
from samllm.samples.tracks import TrackIndex
from samllm.synthetic import write_synthetic_highd

OFFSETS = (0.0, 0.5, 1.0, 1.5, 2.0)


@pytest.fixture(scope="module")
def phased(tmp_path_factory):
    prefix = write_synthetic_highd(
        tmp_path_factory.mktemp("phases"), num_vehicles=80, num_frames=4000, lane_change_share=0.5, seed=4
    )
    rec = highd.read_recording(highd.find_recordings(prefix)[0])
    table, stats = build_recording_samples(rec, SampleConfig(lc_offsets=OFFSETS))
    return prefix, rec, table, stats


def test_offsets_are_validated():
    for bad in ((), (0.0, 0.0), (-0.5,), (4.0,)):
        with pytest.raises(SamllmError, match="lc_offsets"):
            SampleConfig(lc_offsets=bad)


def test_each_event_is_sampled_once_per_phase_before_its_crossing(phased):
    _, rec, table, stats = phased
    events = detect_lane_changes(TrackIndex(rec))
    crossing = dict(zip(events.agent_id.tolist(), events.t_ins.tolist(), strict=True))
    label = dict(zip(events.agent_id.tolist(), events.intention.tolist(), strict=True))
    lc = table.filter(pc.greater(table.column("intention"), 0)).to_pylist()
    n_events = len({r["agent_id"] for r in lc})
    assert n_events > 10 and stats["lane_change_phases"] == {f"{o:g}": n_events for o in OFFSETS}
    for r in lc:
        assert r["t_ins"] == pytest.approx(crossing[r["agent_id"]] - r["lc_offset_s"], abs=1e-9)
        assert r["intention"] == label[r["agent_id"]] and r["kind"] == "lane_change"
        assert r["hist_x"][-1] == 0.0 and r["hist_y"][-1] == 0.0
    keep = table.filter(pc.equal(table.column("intention"), 0))
    assert keep.num_rows > 0 and keep.column("lc_offset_s").null_count == keep.num_rows


def test_each_phases_sam_target_reproduces_the_truth(phased):
    _, _, table, _ = phased
    lc = table.filter(pc.greater(table.column("intention"), 0))
    off = lc.column("lc_offset_s").to_numpy()
    params = np.column_stack([lc.column(f"sam_{p}").to_numpy() for p in sam.PARAM_NAMES])
    times = np.array([1.0, 2.0, 3.0, 4.0])
    y_sam = sam.lateral(sam.DEFAULT_MODEL, params, times)
    y_true = np.asarray(pc.list_flatten(lc.column("ans4_y")).to_numpy()).reshape(-1, 4)
    for o in OFFSETS:
        m = np.isclose(off, o)
        rmse = lc.column("sam_rmse").to_numpy()[m]
        # Synthetic classical-SAM lane changes of 5 s: the consistent model is exact at the crossing and
        # within 0.11 m (lateral RMSE over the 4 s window) when the sample is taken up to 2 s earlier.
        assert rmse.max() < (0.005 if o == 0 else 0.11), o
        assert np.abs(y_sam[m] - y_true[m]).max() < 0.25, o
    # Earlier phases see less of the lateral motion: the lateral speed at the sample time falls with the
    # offset.
    vy = np.abs(lc.column("vy").to_numpy())
    means = [vy[np.isclose(off, o)].mean() for o in OFFSETS]
    assert all(a > b for a, b in zip(means, means[1:], strict=False))


def test_the_phase_is_never_shown_to_a_predictor(phased):
    _, _, table, _ = phased
    assert "lc_offset_s" in table.column_names and "lc_offset_s" not in strip_future(table).column_names


def test_dataset_cli_lc_offsets(phased, tmp_path):
    prefix = phased[0]
    out = tmp_path / "ds"
    with pytest.raises(SystemExit) as exc:
        main(["dataset", str(prefix), str(out), "--lc-offsets", "0,1,2"])
    assert exc.value.code == 0
    table = pq.read_table(out / "samples.parquet")
    assert sorted(set(table.column("lc_offset_s").drop_null().to_pylist())) == [0.0, 1.0, 2.0]
    stats = json.loads((out / "stats.json").read_text())
    assert stats["config"]["lc_offsets"] == [0.0, 1.0, 2.0]
    with pytest.raises(SystemExit) as exc:
        main(["dataset", str(prefix), str(out), "--lc-offsets", "0,x"])
    assert exc.value.code == 2


def test_offset_texts():
    from samllm.samples.config import parse_offsets

    assert parse_offsets("horizon") == tuple(round(0.2 * k, 6) for k in range(20))
    assert parse_offsets("horizon", 2.0) == (0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8)
    assert parse_offsets("horizon:0.5") == (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5)
    assert parse_offsets("0:4:1.5") == (0.0, 1.5, 3.0)
    assert parse_offsets("0, 0.5,1") == (0.0, 0.5, 1.0)
    for bad, what in (
        ("0:4", "expected seconds"),
        ("horizons", "expected seconds"),
        ("0:4:0", "step must be a positive"),
        ("0:4:nan", "step must be a positive"),
        ("0:400:0.01", "at most 200"),
    ):
        with pytest.raises(SamllmError, match=what):
            parse_offsets(bad)


@pytest.fixture(scope="module")
def whole_horizon(phased):
    from samllm.samples.config import parse_offsets

    _, rec, _, _ = phased
    cfg = SampleConfig(lc_offsets=parse_offsets("horizon"))
    table, stats = build_recording_samples(rec, cfg)
    return rec, cfg, table, stats


def test_a_lane_change_sample_is_any_time_whose_crossing_lies_within_the_horizon(whole_horizon):
    """Every lane-change sample has its vehicle's crossing inside (t_ins, t_ins + horizon], the label of
    that crossing, and a truth that reaches the new lane before the horizon ends; offsets every 0.2 s."""
    rec, cfg, table, stats = whole_horizon
    events = detect_lane_changes(TrackIndex(rec))
    crossing = dict(zip(events.agent_id.tolist(), events.t_ins.tolist(), strict=True))
    label = dict(zip(events.agent_id.tolist(), events.intention.tolist(), strict=True))
    lc = table.filter(pc.greater(table.column("intention"), 0)).to_pylist()
    seen = set()
    for r in lc:
        ahead = crossing[r["agent_id"]] - r["t_ins"]
        assert 0 <= ahead < cfg.horizon_s and ahead == pytest.approx(r["lc_offset_s"], abs=1e-9)
        assert r["intention"] == label[r["agent_id"]]
        sign = 1 if r["intention"] == 1 else -1
        # the synthetic lanes are 3.5-3.75 m wide and vehicles start near their lane's centre: at the end of
        # the horizon, which lies after the crossing, the truth is more than a third of a lane across
        assert sign * r["ans4_y"][-1] > 1.2, (r["sample_id"], r["lc_offset_s"])
        seen.add(r["lc_offset_s"])
    assert {0.0, 1.0, 2.0, 3.0, 3.4} <= seen
    # each offset is counted in the stats; the SAM fit is exact at the crossing and within 0.11 m (lateral
    # RMSE over the window) up to 3.4 s before it. Earlier, the manoeuvre of these 5 s synthetic lane
    # changes starts after the sample time, which SAM (motion from t = 0) cannot fit: dropped and counted.
    phases = stats["lane_change_phases"]
    n_events = phases["0"]
    assert n_events > 10 and all(phases[f"{o:g}"] == n_events for o in (0.0, 1.0, 2.0, 3.0))
    assert phases["3.8"] == 0 and stats["dropped"]["lane_change:sam_fit_failed"] >= n_events
    rmse = np.array([r["sam_rmse"] for r in lc])
    assert rmse.max() < 0.11


def test_keep_samples_have_no_crossing_within_the_horizon_and_margin(whole_horizon):
    rec, cfg, table, _ = whole_horizon
    events = detect_lane_changes(TrackIndex(rec))
    keep = table.filter(pc.equal(table.column("intention"), 0)).to_pylist()
    assert len(keep) > 100
    for r in keep:
        t = events.t_ins[events.agent_id == r["agent_id"]]
        lo = r["t_ins"] - cfg.history_s - cfg.keep_margin_s
        hi = r["t_ins"] + cfg.gap_s + cfg.horizon_s + cfg.keep_margin_s
        assert not ((t >= lo) & (t <= hi)).any(), r["sample_id"]


def test_dataset_cli_lc_offsets_horizon(phased, tmp_path, capsys):
    prefix = phased[0]
    out = tmp_path / "ds"
    with pytest.raises(SystemExit) as exc:
        main(["dataset", str(prefix), str(out), "--lc-offsets", "horizon:1"])
    assert exc.value.code == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["config"]["lc_offsets"] == [0.0, 1.0, 2.0, 3.0]
    with pytest.raises(SystemExit) as exc:
        main(["dataset", str(prefix), str(out), "--lc-offsets", "0:4:0"])
    assert exc.value.code == 2 and "step must be a positive" in capsys.readouterr().err
