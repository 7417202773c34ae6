"""One opener: every command reads inputs through samllm.sources; a new format is one Source +
registration."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from samllm import schema
from samllm.cli.main import main
from samllm.errors import SourceError
from samllm.lanes import assign_lane_ids, lanes_table, straight_lanes
from samllm.recording import Recording
from samllm.sources import detect, open_recordings, register_source, source_names, unregister_source

LANES_Y = [-1.75 - 3.5 * k for k in range(-1, 3)]  # markings of 3 lanes along +x (y up), 3.5 m wide


class ToyCsv:
    """A toy format: `toy.csv` with a `# toy` first line, then `t,id,x,y,vx,vy` rows at 10 Hz."""

    name = "toy"

    def looks_like(self, path: Path) -> bool:
        if not (path.is_file() and path.suffix == ".csv"):
            return False
        with open(path, encoding="utf-8") as fh:
            return fh.readline().strip() == "# toy"

    def count(self, path: Path, recordings=None, **opts) -> int:
        return 1

    def read(self, path: Path, recordings=None, **opts) -> Iterator[Recording]:
        with open(path, encoding="utf-8") as fh:
            fh.readline()
            rows = list(csv.DictReader(fh))
        if not rows:
            raise SourceError("no rows", path)
        col = {k: np.array([float(r[k]) for r in rows]) for k in ("t", "id", "x", "y", "vx", "vy")}
        frame = np.round(col["t"] * 10).astype(np.int64) + 1
        ids = col["id"].astype(np.int64)
        lanes = lanes_table(straight_lanes("toy", 2, 1, sorted(LANES_Y, reverse=True), (0.0, 2000.0)))
        lane = assign_lane_ids(col["x"], col["y"], np.full(len(ids), 2), lanes)
        order = np.lexsort((ids, frame))
        n = len(order)
        tracks = pa.table(
            {
                "recording_id": ["toy"] * n,
                "frame": pa.array(frame[order], pa.int32()),
                "t": col["t"][order],
                "agent_id": ids[order],
                "x": col["x"][order],
                "y": col["y"][order],
                "vx": col["vx"][order],
                "vy": col["vy"][order],
                "ax": np.zeros(n),
                "ay": np.zeros(n),
                "heading": np.zeros(n),
                "length": np.full(n, 4.5),
                "width": np.full(n, 1.8),
                "lane_id": pa.array(lane[order], pa.int16(), mask=lane[order] == 0),
            }
        )
        uid = np.unique(ids)
        agents = pa.table(
            {
                "recording_id": ["toy"] * len(uid),
                "agent_id": uid,
                "class": ["car"] * len(uid),
                "length": [4.5] * len(uid),
                "width": [1.8] * len(uid),
                "driving_direction": pa.array([2] * len(uid), pa.int8()),
                "first_frame": pa.array([int(frame[ids == a].min()) for a in uid], pa.int32()),
                "last_frame": pa.array([int(frame[ids == a].max()) for a in uid], pa.int32()),
                "num_lane_changes": pa.array([0] * len(uid), pa.int16()),
            }
        )
        meta = {
            "recording_id": "toy",
            "source": "toy",
            "source_path": str(path),
            "speed_limit": None,
            "location_id": None,
            "month": None,
            "weekday": None,
            "start_time": None,
            "frame_rate": 10.0,
            "first_frame": int(frame.min()),
            "num_frames": int(frame.max() - frame.min() + 1),
            "duration": float(col["t"].max() - col["t"].min()),
            "num_agents": len(uid),
            "lanes_inferred": False,
            "schema_version": schema.version(),
        }
        yield Recording(meta, tracks, agents, lanes).validated(str(path))


@pytest.fixture()
def toy(tmp_path):
    register_source(ToyCsv())
    path = tmp_path / "drive.csv"
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("# toy\nt,id,x,y,vx,vy\n")
        for k in range(100):  # two cars, 10 s at 10 Hz, 25 and 30 m/s on two lanes
            t = k / 10
            fh.write(f"{t:.1f},1,{10 + 25 * t:.3f},-3.5,25,0\n{t:.1f},2,{40 + 30 * t:.3f},-7.0,30,0\n")
    yield path
    unregister_source("toy")


def test_a_registered_source_is_detected_and_read_by_every_command(toy, tmp_path, capsys):
    assert "toy" in source_names() and detect(toy) == "toy"
    opened = open_recordings(toy)
    assert len(opened) == 1
    rec = next(iter(opened))
    assert rec.agents.num_rows == 2 and rec.tracks.num_rows == 200
    lanes = rec.tracks.column("lane_id").to_pylist()
    assert set(lanes) == {1, 2}  # y = -3.5 and -7.0 fall on two different lanes
    for args in (["info", str(toy)], ["convert", str(toy), str(tmp_path / "out")], ["stats", str(toy)]):
        with pytest.raises(SystemExit) as exc:
            main(args)
        assert exc.value.code == 0, capsys.readouterr().err
    assert (tmp_path / "out" / "toy.mcap").is_file() and (
        tmp_path / "out" / "toy" / "recording.json"
    ).is_file()
    # The converted folder is read back by the built-in source; a folder of them by the folder source.
    assert detect(tmp_path / "out" / "toy") == "converted" and detect(tmp_path / "out") == "folder"
    assert len(open_recordings(tmp_path / "out")) == 1


def test_without_the_registration_the_file_is_no_source(toy):
    unregister_source("toy")
    with pytest.raises(SourceError, match="not a recognised source"):
        detect(toy)


def test_one_opener_behind_the_old_entry_points(synthetic_prefix, tmp_path):
    """load_recording and the dataset and stats openers all go through samllm.sources."""
    from samllm.dataset import open_inputs
    from samllm.sources import load_recording
    from samllm.stats import iter_any
    from samllm.store import save_parquet

    rec = load_recording(synthetic_prefix)
    save_parquet(rec, tmp_path / "conv" / "01")
    assert len(open_recordings(synthetic_prefix)) == 1 == len(list(open_recordings(synthetic_prefix)))
    n, it = open_inputs(tmp_path / "conv")
    assert n == 1 and next(it).tracks.num_rows == rec.tracks.num_rows
    assert [r.recording_id for r in iter_any(tmp_path / "conv")] == ["01"]
    with pytest.raises(SourceError, match="folder of converted recordings"):
        open_inputs(tmp_path / "empty_does_not_exist")
