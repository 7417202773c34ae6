"""Prompts: chain-of-thought rules, the three answer formats, strict parser round trip and errors, sizes."""

from __future__ import annotations

import numpy as np
import pytest

from samllm import sam
from samllm.converters import highd
from samllm.dataset import add_texts
from samllm.predictors.kinematic import KinematicPredictor
from samllm.prompts import (
    FORMATS,
    answer_text,
    build_messages,
    build_prompt_messages,
    notable_features,
    output_size,
    parse_answer,
    potential_behavior,
    size_report,
    system_text,
    trajectory_at,
)
from samllm.prompts.parse import absolute_points
from samllm.prompts.render import num
from samllm.samples.build import build_recording_samples
from samllm.synthetic import write_synthetic_highd


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    prefix = write_synthetic_highd(tmp_path_factory.mktemp("p"), num_vehicles=120, num_frames=5000, seed=7)
    table, _ = build_recording_samples(highd.read_recording(highd.find_recordings(prefix)[0]))
    return add_texts(table).to_pylist()


def _row(**kw):
    base = {
        "sample_id": "s",
        "num_lanes": 3,
        "lane_position": "middle",
        "class": "car",
        "length": 4.5,
        "width": 1.8,
        "vx": 30.0,
        "vy": 0.0,
        "ax": 0.0,
        "ay": 0.0,
        "hist_t": [-2.0, -1.6, -1.2, -0.8, -0.4, 0.0],
        "hist_x": [-60.0, -48.0, -36.0, -24.0, -12.0, 0.0],
        "hist_y": [0.0] * 6,
        "intention": 0,
        "ans4_x": [30.0, 60.0, 90.0, 120.0],
        "ans4_y": [0.0] * 4,
        "ans20_x": list(np.arange(1, 21) * 6.0),
        "ans20_y": [0.0] * 20,
        "sam_W": None,
        "sam_D": None,
        "sam_v0": None,
        "sam_dvx": None,
    }
    base.update(kw)
    return base


def test_render_parse_is_the_identity_on_every_generated_sample(rows):
    assert len(rows) > 50 and {r["intention"] for r in rows} == {0, 1, 2}
    for row in rows:
        for fmt in FORMATS:
            text = row[f"answer_{fmt}"]
            assert text == answer_text(row, fmt)
            p = parse_answer(text, fmt)
            assert p.ok, (row["sample_id"], fmt, p.reason)
            assert p.intention == row["intention"]
            rebuilt = dict(row)
            if p.sam_params is not None:
                assert fmt in ("sam", "sam_cv", "sam_ca") and row["intention"] > 0
                for k, v in p.sam_params.items():
                    assert v == float(num(row[f"sam_{k}"]))
                    rebuilt[f"sam_{k}"] = v
            else:
                cx, cy = ("ans20_x", "ans20_y") if fmt == "lc20" else ("ans4_x", "ans4_y")
                pts = absolute_points(p, row["vx"], row["ax"])
                if fmt in ("sam_cv", "sam_ca"):  # x printed as an offset from a baseline: rounded after it
                    a = np.clip(row["ax"], -4.0, 4.0) if fmt == "sam_ca" else 0.0
                    np.testing.assert_allclose(
                        p.points[:, 0],
                        [
                            float(num(x - row["vx"] * t - 0.5 * a * t * t))
                            for x, t in zip(row[cx], (1, 2, 3, 4), strict=True)
                        ],
                        atol=1e-9,
                    )
                    np.testing.assert_allclose(pts[:, 0], row[cx], atol=0.005 + 1e-9)
                else:
                    np.testing.assert_allclose(pts[:, 0], [float(num(v)) for v in row[cx]], atol=1e-9)
                np.testing.assert_allclose(p.points[:, 1], [float(num(v)) for v in row[cy]], atol=1e-9)
                rebuilt[cx], rebuilt[cy] = pts[:, 0].tolist(), p.points[:, 1].tolist()
            assert answer_text(rebuilt, fmt) == text


def test_messages_shape_and_no_ground_truth_in_the_prompt(rows):
    row = next(r for r in rows if r["intention"] == 1)
    msgs = build_messages(row, "sam")
    assert [m["role"] for m in msgs] == ["system", "user", "assistant"]
    prompt = build_prompt_messages(
        {k: v for k, v in row.items() if not k.startswith(("gt_", "ans", "sam_", "intention"))}, "sam"
    )
    assert prompt == msgs[:2]
    assert "SAM:" in msgs[2]["content"] and "Trajectory" not in msgs[2]["content"]
    assert "three-lane highway" in msgs[1]["content"] and "(0.00,0.00)]" in msgs[1]["content"]
    assert 'Trajectory: "[' in build_messages(row, "lc4")[2]["content"]


_HEAD = "Thought:\n- Notable features: x\n- Potential behavior: y\nFinal Answer:\n"


@pytest.mark.parametrize(
    "text, reason",
    [
        ("", "empty answer"),
        (
            'Final Answer:\n- Intention: "0: Keep lane"\n'
            '- Trajectory: "[(1.00,0.00), (2.00,0.00), (3.00,0.00), (4.00,0.00)]"',
            "line 1: expected 'Thought:'",
        ),
        ("Thought:\n- Notable features: x\nFinal Answer:", "Potential behavior"),
        (
            'Thought:\n- Notable features: x\n- Potential behavior: y\n- Intention: "0: Keep lane"',
            "expected 'Final Answer:'",
        ),
        (
            _HEAD + '- Intention: "3: Keep lane"\n- Trajectory: "[]"',
            "is not 0, 1 or 2",
        ),
        (
            _HEAD + '- Intention: "1: Keep lane"\n- Trajectory: "[]"',
            "does not match",
        ),
        (
            _HEAD + '- Intention: "0: Keep lane"\n- Trajectory: "[(1.00,0.00), (2.00,0.00)]"',
            "needs 4 points, found 2",
        ),
        (
            _HEAD + '- Intention: "0: Keep lane"\n- Trajectory: "[(1.00,0.00), (2.00,abc), (3,0), (4,0)]"',
            "list '[(x,y), ...]' of numbers",
        ),
        (
            _HEAD + '- Intention: "0: Keep lane"\n- Trajectory: "[(1,0), (2,0), (3,0), (4,0)]"\nmore',
            "unexpected text after the answer",
        ),
        (
            _HEAD + '- Intention: "0: Keep lane"',
            "the text ends",
        ),
    ],
)
def test_malformed_answers_report_the_reason(text, reason):
    p = parse_answer(text, "lc4")
    assert not p.ok and reason in p.reason
    with pytest.raises(ValueError, match="malformed"):
        trajectory_at(p, [1.0], 30.0)


def test_sam_format_requires_parameters_for_lane_changes_and_points_for_keep():
    head = "Thought:\n- Notable features: x\n- Potential behavior: y\nFinal Answer:\n"
    pts = '- Trajectory: "[(1.00,0.00), (2.00,0.00), (3.00,0.00), (4.00,0.00)]"'
    params = '- SAM: "W=1.85, D=2.50, v0=1.48, dvx=-0.12"'
    assert parse_answer(head + '- Intention: "1: Left lane change"\n' + params, "sam").sam_params == {
        "W": 1.85,
        "D": 2.5,
        "v0": 1.48,
        "dvx": -0.12,
    }
    bad = parse_answer(head + '- Intention: "1: Left lane change"\n' + pts, "sam")
    assert not bad.ok and "needs '- SAM:" in bad.reason
    bad = parse_answer(head + '- Intention: "0: Keep lane"\n' + params, "sam")
    assert not bad.ok and "Trajectory" in bad.reason
    bad = parse_answer(
        head + '- Intention: "2: Right lane change"\n- SAM: "W=1.85, D=0.00, v0=1.48, dvx=0.00"', "sam"
    )
    assert not bad.ok and "D must be positive" in bad.reason
    bad = parse_answer(
        head + '- Intention: "2: Right lane change"\n- SAM: "W=1.85, v0=1.48, dvx=0.00"', "sam"
    )
    assert not bad.ok and "W=<num>" in bad.reason
    # Free spaces, CRLF and a missing thought (when allowed) are fine.
    ok = parse_answer(
        'Final Answer:\r\n- Intention: "0: Keep lane"\r\n- Trajectory: "[ (1,0),(2, 0) ,(3,0), (4,0) ]"  ',
        "lc4",
        require_thought=False,
    )
    assert ok.ok and ok.points[:, 0].tolist() == [1, 2, 3, 4]


def test_sam_cv_keep_lane_points_are_offsets_from_constant_velocity():
    row = _row(vx=27.5, ans4_x=[27.6, 55.1, 82.4, 109.9], ans4_y=[0.01, 0.02, -0.01, 0.0])
    text = answer_text(row, "sam_cv")
    assert text.endswith('- Trajectory: "[(0.10,0.01), (0.10,0.02), (-0.10,-0.01), (-0.10,0.00)]"')
    p = parse_answer(text, "sam_cv")
    np.testing.assert_allclose(
        trajectory_at(p, np.array([1.0, 2.0, 3.0, 4.0]), 27.5)[:, 0], row["ans4_x"], atol=1e-9
    )
    assert "dx = x - vx*t" in system_text("sam_cv") and "dx" not in system_text("sam")


def test_sam_ca_keep_lane_points_are_offsets_from_constant_acceleration():
    # Braking at 1.5 m/s^2 from 27.5 m/s: x(t) = 27.5 t - 0.75 t^2 = 26.75, 52.0, 75.75, 98.0 m; the truth
    # lies 0.1 m ahead of that at 1 and 2 s and 0.1 m behind at 3 and 4 s.
    row = _row(vx=27.5, ax=-1.5, ans4_x=[26.85, 52.1, 75.65, 97.9], ans4_y=[0.01, 0.02, -0.01, 0.0])
    text = answer_text(row, "sam_ca")
    assert text.endswith('- Trajectory: "[(0.10,0.01), (0.10,0.02), (-0.10,-0.01), (-0.10,0.00)]"')
    p = parse_answer(text, "sam_ca")
    t = np.array([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(trajectory_at(p, t, 27.5, ax0=-1.5)[:, 0], row["ans4_x"], atol=1e-9)
    np.testing.assert_allclose(absolute_points(p, 27.5, -1.5)[:, 0], row["ans4_x"], atol=1e-9)
    # sam_cv writes the braking itself, 12.1 m at 4 s, which the model would have to work out from ax.
    assert answer_text(row, "sam_cv").endswith('(-6.85,-0.01), (-12.10,0.00)]"')
    assert "dx = x - vx*t - ax*t^2/2" in system_text("sam_ca") and "ax*t^2" not in system_text("sam_cv")


def test_sam_ca_clips_the_acceleration_like_the_ca_baseline():
    # A 9 m/s^2 spike is read as 4 m/s^2 (CA_MAX_ABS_ACCEL), as the ca predictor extrapolates it.
    row = _row(vx=20.0, ax=9.0, ans4_x=[22.0, 48.0, 78.0, 112.0], ans4_y=[0.0, 0.0, 0.0, 0.0])
    text = answer_text(row, "sam_ca")
    assert text.endswith('- Trajectory: "[(0.00,0.00), (0.00,0.00), (0.00,0.00), (0.00,0.00)]"')
    p = parse_answer(text, "sam_ca")
    np.testing.assert_allclose(absolute_points(p, 20.0, 9.0)[:, 0], row["ans4_x"], atol=1e-9)
    ca = KinematicPredictor("ca", use_acceleration=True).predict([row])[0]
    np.testing.assert_allclose(ca.points[:, 0], row["ans4_x"], atol=1e-9)


def test_trajectory_at_rebuilds_points_and_sam_curves():
    head = "Thought:\n- Notable features: x\n- Potential behavior: y\nFinal Answer:\n"
    p = parse_answer(
        head
        + '- Intention: "0: Keep lane"\n'
        + '- Trajectory: "[(30.00,1.00), (60.00,2.00), (90.00,2.00), (120.00,2.00)]"',
        "lc4",
    )
    xy = trajectory_at(p, [0.0, 0.5, 1.0, 2.5, 4.0, 5.0], 30.0)
    np.testing.assert_allclose(xy, [[0, 0], [15, 0.5], [30, 1], [75, 2], [120, 2], [150, 2]])
    q = parse_answer(
        head + '- Intention: "1: Left lane change"\n- SAM: "W=1.85, D=2.50, v0=1.48, dvx=-0.12"', "sam"
    )
    t = np.linspace(0, 4, 11)
    x, y = sam.evaluate("consistent", np.array([[1.85, 2.5, 1.48, -0.12]]), t, 30.0)
    np.testing.assert_allclose(trajectory_at(q, t, 30.0, model="consistent"), np.column_stack([x[0], y[0]]))


def test_chain_of_thought_rules():
    calm = _row()
    assert notable_features(calm) == ["Ahead is free", "Left front is free", "Right front is free"]
    assert potential_behavior(calm, 0) == "Normal Keep lane"
    busy = _row(
        vy=0.5,
        ax=-1.5,
        ay=0.3,
        lane_position="rightmost",
        **{"class": "truck"},
        nb_ahead_id=5,
        nb_ahead_vx=25.0,
        nb_ahead_dx=30.0,
        nb_left_front_id=6,
        nb_left_front_vx=35.0,
        nb_left_front_dx=20.0,
    )
    feats = notable_features(busy)
    assert feats[:2] == ["lateral speed vy = 1.80 km/h (moving left)", "ax = -1.50 m/s^2 (decelerating)"]
    assert {
        "Ahead is block",
        "Left front is free",
        "No right lane",
        "Driving on the rightmost lane",
        "Target is a truck",
    } <= set(feats)
    assert potential_behavior(busy, 1) == "Change to the left lane for overtaking"
    assert potential_behavior(busy, 0) == "Following and Keep lane"
    assert notable_features(_row(vy=0.39, ax=0.99)) == notable_features(calm)  # below both thresholds
    blocked = _row(nb_right_front_id=3, nb_right_front_vx=20.0)
    assert potential_behavior(blocked, 2) == "Irregular right lane changes"
    assert potential_behavior(_row(), 2) == "Change right to the slow lane"
    # ay is the vehicle's own value (LC-LLM's data had ay = -ax).
    prompt = build_prompt_messages(busy, "lc4")[1]["content"]
    assert "ax=-1.50, ay=0.30" in prompt


def test_output_sizes(rows):
    lc = next(r for r in rows if r["intention"] > 0)
    assert output_size(lc["answer_sam"])["numbers"] == 4
    assert output_size(lc["answer_lc4"])["numbers"] == 8
    assert output_size(lc["answer_lc20"])["numbers"] == 40
    rep = size_report(
        {f: [r[f"answer_{f}"] for r in rows] for f in FORMATS},
        [r["intention"] for r in rows],
        tokenizer=lambda s: s.split(),
    )
    assert rep["sam"]["lane_change_numbers_saved_vs_lc20"] == pytest.approx(0.9)
    assert rep["sam"]["lane_change_numbers_saved_vs_lc4"] == pytest.approx(0.5)
    assert rep["sam"]["numbers_keep"] == 8
    assert rep["sam"]["tokens_lane_change"] < rep["lc20"]["tokens_lane_change"]
    assert rep["sam"]["characters_lane_change"] < rep["lc4"]["characters_lane_change"]
