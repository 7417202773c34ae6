"""The consistency validator: clean on the embedded sample and the synthetic generator, and catching
inconsistencies planted into a copy of the sample."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from samllm.converters.highd import find_recordings, read_recording
from samllm.converters.highd_check import check_highd
from samllm.recording import Recording
from samllm.synthetic import write_synthetic_highd
from samllm.validate import check_recording, inspect_recording

SAMPLE = Path(__file__).resolve().parent.parent / "sample"


@pytest.fixture(scope="module")
def rec() -> Recording:
    return read_recording(find_recordings(SAMPLE, {1})[0])


def _set(table: pa.Table, col: str, rows, value) -> pa.Table:
    arr = table.column(col).combine_chunks()
    mask = np.asarray(arr.is_null()).copy()
    vals = arr.fill_null(0).to_numpy(zero_copy_only=False).copy()
    vals[rows] = value
    mask[rows] = False
    return table.set_column(table.schema.get_field_index(col), col, pa.array(vals, arr.type, mask=mask))


def _with_tracks(rec: Recording, tracks: pa.Table) -> Recording:
    return Recording(dict(rec.meta), tracks, rec.agents, rec.lanes)


def _row_with(rec: Recording, col: str) -> int:
    return int(np.flatnonzero(~np.asarray(rec.tracks.column(col).is_null()))[100])


def test_sample_is_clean(rec):
    assert check_recording(rec) == []
    assert check_highd(SAMPLE) == []


def test_synthetic_vehicles_driving_through_each_other_are_caught(tmp_path):
    # The kinematic generator ignores other vehicles: faster ones pass through slower ones in one lane.
    write_synthetic_highd(tmp_path, num_vehicles=60, num_frames=1500, seed=2)
    bad = check_highd(tmp_path)
    assert bad and all("pair(s) of boxes intersect" in p for p in bad)


def test_neighbour_without_row_in_frame(rec):
    r = _row_with(rec, "preceding_id")
    bad = check_recording(_with_tracks(rec, _set(rec.tracks, "preceding_id", r, 987654)))
    assert len(bad) == 1 and bad[0].startswith("tracks.preceding_id: 1 row(s) name an agent with no row")
    frame, agent = rec.tracks.column("frame")[r].as_py(), rec.tracks.column("agent_id")[r].as_py()
    assert f"frame {frame} agent {agent} -> 987654" in bad[0]


def test_neighbour_on_wrong_lane_and_side(rec):
    r = _row_with(rec, "preceding_id")
    ahead = rec.tracks.column("preceding_id")[r].as_py()
    bad = check_recording(_with_tracks(rec, _set(rec.tracks, "left_following_id", r, ahead)))
    assert any(
        p.startswith("tracks.left_following_id: 1 row(s) where the neighbour is not on the left lane")
        for p in bad
    )
    assert any(
        p.startswith("tracks.left_following_id: 1 row(s) where the neighbour is not behind") for p in bad
    )
    r = _row_with(rec, "following_id")
    behind = rec.tracks.column("following_id")[r].as_py()
    bad = check_recording(_with_tracks(rec, _set(rec.tracks, "preceding_id", r, behind)))
    assert any(p.startswith("tracks.preceding_id: 1 row(s) where the neighbour is not ahead") for p in bad)
    r = _row_with(rec, "left_preceding_id")
    front = rec.tracks.column("left_preceding_id")[r].as_py()
    bad = check_recording(_with_tracks(rec, _set(rec.tracks, "left_alongside_id", r, front)))
    assert any(
        "left_alongside_id: 1 row(s) where the neighbour does not overlap along the road" in p for p in bad
    )


def test_counts_lane_changes_and_meta(rec):
    agents = _set(rec.agents, "num_lane_changes", 4, rec.agents.column("num_lane_changes")[4].as_py() + 1)
    bad = check_recording(Recording(rec.meta, rec.tracks, agents, rec.lanes))
    assert len(bad) == 1 and bad[0].startswith(
        "agents.num_lane_changes disagrees with lane_id changes for 1 agent"
    )
    meta = dict(rec.meta, num_agents=rec.meta["num_agents"] + 1, num_frames=rec.meta["num_frames"] - 1)
    bad = check_recording(Recording(meta, rec.tracks, rec.agents, rec.lanes))
    assert any(p.startswith("recordings.num_agents is") for p in bad)
    assert any(p.startswith("recordings.num_frames is") for p in bad)
    agents = _set(rec.agents, "last_frame", 0, rec.agents.column("last_frame")[0].as_py() + 5)
    bad = check_recording(Recording(rec.meta, rec.tracks, agents, rec.lanes))
    assert len(bad) == 1 and bad[0].startswith("agents.last_frame disagrees with tracks for 1 agent")


def test_negative_gaps_and_overlaps(rec):
    r = _row_with(rec, "dhw")
    # A negative source headway alone is a lane-assignment artefact (a warning); intersecting boxes are
    # errors.
    res = inspect_recording(_with_tracks(rec, _set(rec.tracks, "dhw", r, -0.5)))
    assert (
        res.errors == []
        and len(res.warnings) == 1
        and res.warnings[0].startswith("tracks.dhw: 1 negative gap")
    )
    # Move a vehicle onto its preceding vehicle: the two boxes overlap on one lane.
    r = _row_with(rec, "preceding_id")
    t = rec.tracks
    p = int(
        np.flatnonzero(
            (t.column("frame").to_numpy() == t.column("frame")[r].as_py())
            & (t.column("agent_id").to_numpy() == t.column("preceding_id")[r].as_py())
        )[0]
    )
    bad = check_recording(_with_tracks(rec, _set(t, "x", r, t.column("x")[p].as_py())))
    assert any(p_.startswith("tracks: 1 pair(s) of boxes intersect") for p_ in bad)


def test_source_lane_ids_must_map_one_to_one(rec):
    lane = rec.tracks.column("lane_id").to_numpy(zero_copy_only=False)
    r = int(np.flatnonzero(lane == 1)[0])
    src = rec.tracks.column("src_lane_id")[r].as_py()
    bad = check_recording(_with_tracks(rec, _set(rec.tracks, "src_lane_id", r, src + 1)))
    assert len(bad) == 1 and "src_lane_id does not map one-to-one to lane_id" in bad[0]


def _copy_sample(tmp_path: Path) -> Path:
    for name in ("01_tracks.csv.gz", "01_tracksMeta.csv.gz", "01_recordingMeta.csv.gz"):
        shutil.copy(SAMPLE / name, tmp_path / name)
    return tmp_path


def _edit_gz(path: Path, edit) -> None:
    lines = gzip.decompress(path.read_bytes()).decode().splitlines()
    path.write_bytes(gzip.compress(("\n".join(edit(lines)) + "\n").encode()))


def test_raw_num_lane_changes_and_rejected_files(tmp_path):
    d = _copy_sample(tmp_path)

    def bump(lines: list[str]) -> list[str]:
        cells = lines[1].split(",")
        cells[-1] = str(int(cells[-1]) + 2)
        return [lines[0], ",".join(cells), *lines[2:]]

    _edit_gz(d / "01_tracksMeta.csv.gz", bump)
    bad = check_highd(d)
    assert bad[0].startswith(
        "01: 01_tracksMeta.csv.gz: numLaneChanges disagrees with laneId changes for 1 vehicle"
    )

    def more_vehicles(lines: list[str]) -> list[str]:
        cells = lines[1].split(",")
        cells[10] = str(int(cells[10]) + 1)  # numVehicles
        return [lines[0], ",".join(cells)]

    _edit_gz(d / "01_recordingMeta.csv.gz", more_vehicles)
    bad = check_highd(d)
    assert len(bad) == 1 and "numVehicles is" in bad[0] and "01_recordingMeta.csv.gz:2" in bad[0]
