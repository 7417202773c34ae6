"""DRIV-EX's re-release of LC-LLM's scenes ({"val": [{"data_id", "goal_label", "scenario"}]}, Llama-3 chat,
reworded): read as it comes, data_id kept as the scene id, goal_label never taken for the truth. Fixtures
are the hand-written scenes of tests/lcllm_fixture.py in DRIV-EX's wording."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from samllm.cli.main import main
from samllm.converters.lcllm import SceneError, parse_record
from samllm.dataset import import_lcllm
from samllm.errors import SourceError
from tests.lcllm_fixture import (
    ANSWERS,
    DRIVEX_IDS,
    EXPECTED,
    SCENES,
    drivex_record,
    drivex_scene,
    write_drivex,
    write_json,
)


def run(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


def test_the_fixture_really_is_in_drivex_wording():
    s = drivex_scene(SCENES[0])
    assert "in the middle lane" in s and "Velocity (km/h)" in s and "Acceleration:" in s
    assert "(within a range of 200 m) is listed as follows:" in s and "located at" not in s


def test_drivex_scenes_read_as_the_same_rows_as_lcllm_s(tmp_path):
    """The same scenes in either release give the same sample fields; only the ids differ (data_id)."""
    drivex, _, _ = import_lcllm(write_drivex(tmp_path / "crash_data_from_GT_data.json"))
    lcllm, _, _ = import_lcllm(write_json(tmp_path / "hand.json"))
    assert drivex.column("agent_id").to_pylist() == [i for i, _ in DRIVEX_IDS]
    assert drivex.column("sample_id").to_pylist() == [f"crash_data_from_GT_data_{i}_0" for i, _ in DRIVEX_IDS]
    # the truth is the assistant's Intention, never goal_label (which differs from it in every fixture)
    assert drivex.column("intention").to_pylist() == [want["intention"] for want in EXPECTED]
    assert all(g != want["intention"] for (_, g), want in zip(DRIVEX_IDS, EXPECTED, strict=True))
    skip = {"sample_id", "recording_id", "agent_id", "split", "prompt", "thought"}
    for a, b in zip(drivex.to_pylist(), lcllm.to_pylist(), strict=True):
        for name, value in b.items():
            if name in skip or name.startswith("answer_"):
                continue
            if isinstance(value, float):
                assert a[name] == pytest.approx(value, abs=1e-12), name
            else:
                assert a[name] == value, name
    row = drivex.to_pylist()[2]
    assert row["lane_position"] == "rightmost" and row["lane_id"] == 1  # "in the right lane"
    np.testing.assert_allclose(row["gt_y"], EXPECTED[2]["ans4_y"], atol=1e-12)


def test_import_cli_on_a_drivex_file(tmp_path, capsys):
    path = write_drivex(tmp_path / "scenes.json")
    assert run("import", "lcllm", str(path), str(tmp_path / "out")) == 0
    out = capsys.readouterr().out
    assert "3 scenes (keep 1, left 1, right 1)" in out
    assert pq.read_table(tmp_path / "out" / "samples.parquet").column("agent_id").to_pylist() == [
        412,
        7,
        90031,
    ]


def _items() -> list[dict]:
    return [
        {"data_id": i, "goal_label": g, "scenario": drivex_record(s, a)}
        for (i, g), s, a in zip(DRIVEX_IDS, SCENES, ANSWERS, strict=True)
    ]


def test_a_duplicated_data_id_names_both_lines(tmp_path):
    items = _items()
    items[2]["data_id"] = items[0]["data_id"]
    path = write_drivex(tmp_path / "dup.json", items)
    with pytest.raises(
        SourceError, match=r"dup.json:\d+: scene 2: data_id 412 is also the id of the scene at line 3"
    ):
        import_lcllm(path)


@pytest.mark.parametrize(
    "change,what",
    [
        (lambda it: it.update(data_id="12"), "data_id must be a non-negative integer"),
        (lambda it: it.update(data_id=-1), "data_id must be a non-negative integer"),
        (lambda it: it.update(data_id=True), "data_id must be a non-negative integer"),
        (lambda it: it.pop("scenario"), "with 'data_id' and 'scenario'"),
        (
            lambda it: it.update(scenario=it["scenario"].replace("<|start_header_id|>assistant", "<|x|>")),
            "no assistant turn",
        ),
        (
            lambda it: it.update(
                scenario=it["scenario"].replace(
                    "<|eot_id|><|start_header_id|>assistant", "<|start_header_id|>assistant"
                )
            ),
            "the user turn is not closed",
        ),
    ],
)
def test_a_malformed_drivex_scene_names_file_line_and_what(tmp_path, change, what):
    items = _items()
    change(items[1])
    path = write_drivex(tmp_path / "bad.json", items)
    with pytest.raises(SourceError) as exc:
        import_lcllm(path)
    # indent=4: "{" line 1, "val": [ line 2, scene 0 lines 3-7, scene 1 starts on line 8
    assert "bad.json:8: scene 1: " in str(exc.value) and what in str(exc.value)


@pytest.mark.parametrize(
    "text,what",
    [
        ('{"val": [', "not closed"),
        ('{"val": []} x', "text after the closing '}'"),
        ('{"val": [], "test": 3}', r'expected "<split>": \[scenes\]'),
        ('{"val": [] "test": []}', "expected ',' or '}'"),
    ],
)
def test_a_malformed_container_names_the_line(tmp_path, text, what):
    path = tmp_path / "c.json"
    path.write_text(text)
    with pytest.raises(SourceError, match=what):
        import_lcllm(path)


def test_every_split_of_the_container_is_read_in_file_order(tmp_path):
    items = _items()
    path = tmp_path / "two.json"
    path.write_text(json.dumps({"val": items[:2], "test": items[2:]}))
    table, _, _ = import_lcllm(path)
    assert table.column("agent_id").to_pylist() == [412, 7, 90031]


def test_a_llama3_record_with_turns_out_of_order_is_refused():
    rec = drivex_record(SCENES[0], ANSWERS[0])
    sys_end = rec.index("<|start_header_id|>user")
    asst = rec.index("<|start_header_id|>assistant")
    swapped = rec[:sys_end] + rec[asst:] + rec[sys_end:asst]
    with pytest.raises(SceneError, match="assistant turn comes before the user turn"):
        parse_record(swapped)
    assert parse_record(rec)["intention"] == 1
