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
