"""Aggregate scene figures per class (samllm.samples.profile) on a hand-made samples table."""

from __future__ import annotations

import pyarrow as pa
import pytest

from samllm.samples.profile import markdown, scene_profile


def _table() -> pa.Table:
    return pa.table(
        {
            "intention": [0, 1, 1, 2, 2],
            "vy": [-0.1, 0.5, 0.1, -0.3, 0.1],
            "vx": [30.0, 25.0, 26.0, 32.0, 31.0],
            "hist_y": [[0.1, 0.0], [-0.8, 0.0], [-0.1, 0.0], [0.4, 0.0], [-0.2, 0.0]],
            "ans4_y": [[0, 0, 0, 0.2], [1, 2, 3, 3.5], [0, 1, 2, 2.5], [0, -1, -2, -3.0], [0, 0, -1, -2.0]],
            "class": ["car", "truck", "truck", "car", "car"],
            "num_lanes": [3, 4, 3, 3, None],
            "nb_ahead_dist": [None, 20.0, None, None, None],
            "nb_ahead_dx": [None, None, 30.0, 50.0, None],
            "nb_ahead_vx": [None, 20.0, 27.0, 33.0, None],
        }
    )


def test_figures_are_signed_toward_the_new_lane():
    p = scene_profile(_table())
    assert p["keep"]["n"] == 1 and p["keep"]["vy_toward"]["median"] == pytest.approx(0.1)
    assert p["left"]["vy_toward"]["median"] == pytest.approx(0.3)  # (0.5 + 0.1) / 2
    assert p["right"]["vy_toward"]["median"] == pytest.approx(0.1)  # 0.3 toward, -0.1 away
    assert p["left"]["hist_move"]["median"] == pytest.approx(0.45)  # 0.8 and 0.1
    assert p["right"]["hist_move"]["median"] == pytest.approx(0.1)  # 0.4 toward, 0.2 away
    assert p["right"]["offset_end"]["median"] == pytest.approx(2.5)
    # the stated distance first (imported scenes), else dx; scenes without a leader counted
    assert p["left"]["leader_gap"]["median"] == pytest.approx(25.0) and p["left"]["no_leader"] == 0
    assert p["left"]["leader_slower"] == 0.5 and p["left"]["truck"] == 1.0 and p["left"]["four_lanes"] == 0.5
    assert p["right"]["no_leader"] == 1 and p["right"]["leader_slower"] == 0.0
    assert p["keep"]["leader_gap"]["median"] is None and p["keep"]["leader_slower"] is None


def test_markdown_has_a_row_per_source_and_class():
    text = markdown({"a": scene_profile(_table())})
    assert "| a | left | 2 | 0.30 (0.12 to 0.48) |" in text
    assert text.count("\n| a |") == 3
