"""LC-LLM data in and out: import of hand-written scenes in LC-LLM's released format, every parsed field
against the text, render -> import -> render identity, file:line errors, the ay = -ax defect, the cv
baseline on imported rows, the lcllm prompt style in `samllm dataset`, and export."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from samllm.cli.main import main
from samllm.converters.lcllm import SceneError, parse_record
from samllm.dataset import import_lcllm
from samllm.errors import SourceError
from samllm.prompts.lcllm import record_text, scene_text
from samllm.samples.slots import SLOTS, slot_column
from tests.lcllm_fixture import ANSWERS, EXPECTED, RECORDS, SCENES, record, write_json


def run(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    path = write_json(tmp_path_factory.mktemp("lcllm") / "llama_val_hand.json")
    table, stats, errors = import_lcllm(path)
    return path, table, stats, errors


@pytest.mark.parametrize("k", range(len(EXPECTED)))
def test_every_field_read_from_the_text(imported, k):
    _, table, _, _ = imported
    row, want = table.to_pylist()[k], EXPECTED[k]
    for name in ("intention", "num_lanes", "lane_position", "lane_id", "class", "ay"):
        assert row[name] == want[name], name
    for name in ("width", "length", "vx", "vy", "ax"):
        assert row[name] == pytest.approx(want[name], abs=1e-12), name
    for name in ("hist_x", "hist_y", "ans4_x", "ans4_y"):
        np.testing.assert_allclose(row[name], want[name], atol=1e-12, err_msg=name)
    assert row["hist_t"] == [-2.0, -1.6, -1.2, -0.8, -0.4, 0.0]
    assert (
        row["gt_t"] == [1.0, 2.0, 3.0, 4.0] and row["gt_x"] == row["ans4_x"] and row["gt_y"] == row["ans4_y"]
    )
    for slot in SLOTS:
        got = tuple(row[slot_column(slot, f)] for f in ("class", "vx", "dist", "dx"))
        if slot in want["nb"]:
            cls, vx, dist, dx = want["nb"][slot]
            assert (
                got[0] == cls and got[1] == pytest.approx(vx, abs=1e-12) and got[2] == dist and got[3] == dx
            )
        else:
            assert got == (None, None, None, None), slot
        assert row[slot_column(slot, "id")] is None and row[slot_column(slot, "dy")] is None
    # Not in LC-LLM's scenes: null, never invented.
    for name in ("frame", "carriageway", "origin_x", "origin_y", "yaw", "ans20_x", "answer_lc20"):
        assert row[name] is None, name
    assert row["sample_id"] == f"llama_val_hand_{k}_0" and row["split"] == "val"
    assert row["kind"] == ("keep" if want["intention"] == 0 else "lane_change")


def test_render_import_render_is_the_identity(imported):
    _, table, _, _ = imported
    for k, row in enumerate(table.to_pylist()):
        assert scene_text(row) == SCENES[k]
        assert record_text(row) == RECORDS[k]
        assert parse_record(record_text(row))["vx"] == row["vx"]


def test_the_ay_defect_is_detected_and_reported(imported, tmp_path, capsys):
    path, _, stats, _ = imported
    assert stats["defects"] == {"ay_equals_minus_ax": 2}  # scenes 0 and 1 print ay = -ax; scene 2 has ax = 0
    assert run("import", "lcllm", str(path), str(tmp_path / "ds")) == 0
    out = capsys.readouterr().out
    assert "3 scenes (keep 1, left 1, right 1)" in out and "ay = -ax in 2 of 3 scenes" in out
    assert json.loads((tmp_path / "ds" / "stats.json").read_text())["defects"]["ay_equals_minus_ax"] == 2


def test_lane_changes_get_a_sam_fit_and_every_format_its_answer_or_null(imported):
    _, table, stats, _ = imported
    rows = table.to_pylist()
    assert stats["sam_fit"]["failed"] == 0
    for row in rows[:2]:
        assert row["sam_fit_ok"] and row["sam_rmse"] < 0.1 and row["answer_sam"].endswith('"')
        assert np.sign(row["sam_W"]) == (1 if row["intention"] == 1 else -1)
    assert rows[2]["sam_W"] is None and '- Trajectory: "[(28.00,0.01)' in rows[2]["answer_sam"]
    assert all(r["answer_lc4"] for r in rows) and all(r["answer_lc20"] is None for r in rows)


def test_json_lines_give_the_same_rows(imported, tmp_path):
    _, table, _, _ = imported
    t2, _, _ = import_lcllm(write_json(tmp_path / "llama_val_hand.jsonl", lines=True))
    assert t2.drop_columns(["split"]).equals(table.drop_columns(["split"]))


def _broken(k: int, old: str, new: str) -> list[str]:
    recs = list(RECORDS)
    assert old in recs[k]
    recs[k] = recs[k].replace(old, new)
    return recs


@pytest.mark.parametrize(
    "old,new,what",
    [
        ("vx=126.00, vy=-0.36", "vx=fast, vy=-0.36", "scene line 3: not a line of LC-LLM's scene format"),
        ("(-14.01,-0.02), (0.0,0.0)", "(0.0,0.0)", "5 historical positions, expected 6"),
        ('"2: Right lane change"', '"2: Left lane change"', "intention '2' with label 'Left lane change'"),
        ("(104.52,-2.20), (139.10,-3.05)]", "(104.52,-2.20)]", "3 points, expected 4"),
        ("(139.10,-3.05)]", "]", "answer trajectory: expected [(x,y), ...]"),
        ("Right side: a car", "Right middle: a car", "scene line 9: unknown slot 'Right middle'"),
        ("  - Type: Truck, with width of 2.50 m and length of 16.20 m\n", "", "lacks its type line"),
        # numbers that overflowed into inf / nan (stored as they came before, exit 0)
        ("vx=126.00", "vx=1" + "0" * 400, "scene line 3: velocity: '1000"),
        ("One point every 0.4s", "One point every 1" + "0" * 400 + "s", "scene line 6: history step: '1000"),
        ("(-14.01,-0.02)", "(-14.01,-1" + "0" * 400 + ")", "positions: a coordinate is not a finite number"),
        ("a four-lane highway", "a 70000-lane highway", "unknown lane count '70000' (1 to 16)"),
        ("(-14.01,-0.02), (0.0,0.0)", ", ".join(["(0.0,0.0)"] * 1001), "positions: more than 1000 points"),
        (
            "last 2 seconds (One point every 0.4s)",
            "last 2000 seconds (One point every 0.4s)",
            "fewer than 1000",
        ),
    ],
)
def test_a_malformed_scene_names_file_line_and_field(tmp_path, capsys, old, new, what):
    path = write_json(tmp_path / "bad.json", _broken(1, old, new))
    with pytest.raises(SourceError) as exc:
        import_lcllm(path)
    # indent=4: "[" on line 1, scene 0 on line 2-4, scene 1's object starts on line 5.
    assert "bad.json:5: scene 1: " in str(exc.value) and what in str(exc.value)
    assert run("import", "lcllm", str(path), str(tmp_path / "out")) == 2
    assert "bad.json:5" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_skip_bad_keeps_the_good_scenes(tmp_path, capsys):
    path = write_json(tmp_path / "bad.jsonl", _broken(1, "vx=126.00", "vx=x"), lines=True)
    assert run("import", "lcllm", str(path), str(tmp_path / "out"), "--skip-bad") == 0
    assert "bad.jsonl:2: scene 1" in capsys.readouterr().err
    assert pq.read_table(tmp_path / "out" / "samples.parquet").column("agent_id").to_pylist() == [0, 2]


@pytest.mark.parametrize(
    "text,what",
    [
        ('[{"text": "x"}', "not a chat record"),
        ('[{"text": ' + json.dumps(RECORDS[0]) + "}", "not closed"),
        ('[{"txt": "x"}]', "expected an object with a 'text' string"),
        ("", "empty file"),
        (
            "[" + json.dumps({"text": RECORDS[0]}) + " " + json.dumps({"text": RECORDS[1]}) + "]",
            "expected ',' or ']'",
        ),
    ],
)
def test_malformed_json(tmp_path, text, what):
    path = tmp_path / "f.json"
    path.write_text(text)
    with pytest.raises(SourceError, match=what):
        import_lcllm(path)


def test_scene_error_for_a_record_without_answer():
    with pytest.raises(SceneError, match="no Intention"):
        parse_record(record(SCENES[0], "Thought:\n  - Potential behavior: x.\nFinal Answer:\n"))
    assert parse_record(record(SCENES[2], ANSWERS[2]))["intention"] == 0


def test_cv_on_imported_rows_is_constant_velocity_from_the_scenes_own_speeds(imported, tmp_path):
    path, _, _, _ = imported
    ds = tmp_path / "ds"
    assert run("import", "lcllm", str(path), str(ds)) == 0
    out = tmp_path / "cv.parquet"
    assert run("predict", str(ds), "--predictor", "cv", "--split", "all", "--out", str(out)) == 0
    pred = pq.read_table(out).to_pylist()
    kmh = [(90.00, 2.52), (126.00, -0.36), (100.80, -0.00)]
    for p, (vx, vy) in zip(pred, kmh, strict=True):
        xy = np.asarray(p["traj_xy"] if "traj_xy" in p else list(zip(p["traj_x"], p["traj_y"], strict=True)))
        t = np.asarray(p["traj_t"])
        np.testing.assert_allclose(xy[:, 0], vx / 3.6 * t, atol=1e-9)
        np.testing.assert_allclose(xy[:, 1], vy / 3.6 * t, atol=1e-9)
    assert run("evaluate", str(out), "--against", str(ds), "--out", str(tmp_path / "ev"), "--no-plots") == 0
    rep = json.loads((tmp_path / "ev" / "report.json").read_text())
    assert rep


def test_dataset_prompt_style_lcllm(synthetic_prefix, tmp_path):
    out = tmp_path / "ds"
    assert run("dataset", str(synthetic_prefix), str(out), "--prompt-style", "lcllm") == 0
    table = pq.read_table(out / "samples.parquet")
    row = table.to_pylist()[0]
    assert row["prompt"] == scene_text(row) and row["prompt"].startswith("The target vehicle is driving on a")
    line = json.loads((out / "jsonl" / "sam" / "train.jsonl").read_text().splitlines()[0])
    assert line["prompt_style"] == "lcllm" and line["messages"][1]["content"].startswith("The target vehicle")
    assert json.loads((out / "stats.json").read_text())["prompt_style"] == "lcllm"


def test_export_then_import_gives_the_same_scenes(imported, tmp_path):
    path, table, _, _ = imported
    ds = tmp_path / "ds"
    assert run("import", "lcllm", str(path), str(ds)) == 0
    out = tmp_path / "llama_val_again.json"
    assert run("export", "lcllm", str(ds), str(out)) == 0
    assert [r["text"] for r in json.loads(out.read_text())] == RECORDS
    again, _, _ = import_lcllm(out, recording_id="llama_val_hand")
    assert again.equals(table)
