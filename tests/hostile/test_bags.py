"""Hostile values in ROS bags: NaN/inf and physically impossible states are dropped with a warning, and
every MCAP samllm writes is valid JSON that samllm and an independent JSON parser read back."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from rosbag_fixtures import known_recording, write_bag  # noqa: E402

from samllm.cli.main import main  # noqa: E402
from samllm.recording import Recording  # noqa: E402
from samllm.store.mcap_reader import open_reader  # noqa: E402


def run(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


def _with(rec: Recording, col: str, rows: np.ndarray, value: float) -> Recording:
    arr = rec.tracks.column(col).to_numpy().copy()
    arr[rows] = value
    tracks = rec.tracks.set_column(rec.tracks.schema.get_field_index(col), col, pa.array(arr))
    return Recording(dict(rec.meta), tracks, rec.agents, rec.lanes)


@pytest.mark.parametrize(
    "col,value,what",
    [
        ("vx", float("nan"), "non-finite"),
        ("vy", float("inf"), "non-finite"),
        ("vx", 400.0, "beyond physical bounds"),
        ("x", 1e308, "beyond physical bounds"),
    ],
)
def test_bad_states_are_dropped_and_the_mcap_is_valid_json(tmp_path, capsys, col, value, what):
    rec = known_recording(tmp_path / "k", num_vehicles=6, num_frames=120, seed=2)
    bad = _with(rec, col, np.arange(10, 20), value)
    bag = write_bag(bad, tmp_path / "b.bag", "ros1", "derived", "map")
    assert run("convert", str(bag), str(tmp_path / "out")) == 0
    err = capsys.readouterr().err
    assert what in err and "were dropped" in err and "Traceback" not in err
    (mcap,) = (tmp_path / "out").glob("*.mcap")
    with open(mcap, "rb") as fh:
        for _s, _c, msg in open_reader(fh).iter_messages():
            json.loads(msg.data, parse_constant=lambda c: pytest.fail(f"bare {c} in {mcap}"))
    assert run("info", str(mcap)) == 0  # samllm reads it back (the kinematic fixture has overlapping boxes)
