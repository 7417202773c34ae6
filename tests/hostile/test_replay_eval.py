"""Replays of replays hold one set of predictions; evaluate never pools different adapters nor one file
twice."""

from __future__ import annotations

import json
from collections import Counter

import pytest

from samllm.cli.main import main
from samllm.errors import SamllmError
from samllm.evaluate.metrics import EvalSet, pool
from samllm.store import save_mcap
from samllm.store.mcap_reader import open_reader


def run(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


def channels(path):
    with open(path, "rb") as fh:
        reader = open_reader(fh)
        summary = reader.get_summary()
        topics = Counter(c.topic for c in summary.channels.values())
        meta = [m.name for m in reader.iter_metadata()]
    return topics, meta


def test_a_replay_of_a_replay_holds_only_the_new_predictions(synthetic_recording, tmp_path, capsys):
    src = save_mcap(synthetic_recording, tmp_path / "01.mcap")
    assert run("replay", str(src), str(tmp_path / "cv.mcap"), "--predictor", "cv", "--limit", "20") == 0
    assert (
        run(
            "replay",
            str(tmp_path / "cv.mcap"),
            str(tmp_path / "ca.mcap"),
            "--predictor",
            "ca",
            "--limit",
            "20",
        )
        == 0
    )
    topics, meta = channels(tmp_path / "ca.mcap")
    assert all(n == 1 for n in topics.values()) and topics["/samllm/prediction"] == 1
    assert meta.count("samllm.replay") == 1
    capsys.readouterr()
    assert run("evaluate", str(tmp_path / "ca.mcap"), "--no-plots") == 0
    out = capsys.readouterr().out
    assert "| ca |" in out and "| cv |" not in out


def test_the_same_file_twice_is_refused(synthetic_recording, tmp_path, capsys):
    src = save_mcap(synthetic_recording, tmp_path / "01.mcap")
    assert run("replay", str(src), str(tmp_path / "cv.mcap"), "--predictor", "cv", "--limit", "10") == 0
    assert run("evaluate", str(tmp_path / "cv.mcap"), str(tmp_path / "cv.mcap")) == 2
    assert "given twice" in capsys.readouterr().err
    (tmp_path / "copy.mcap").write_bytes((tmp_path / "cv.mcap").read_bytes())
    assert run("evaluate", str(tmp_path / "cv.mcap"), str(tmp_path / "copy.mcap")) == 2
    assert "predicted twice" in capsys.readouterr().err


def _set(name, sha, ids):
    import numpy as np

    n = len(ids)
    z = np.zeros((n, 4, 2))
    return EvalSet(
        name=name,
        true_intention=np.zeros(n, int),
        pred_intention=np.zeros(n, int),
        pred_xy=z,
        true_xy=z,
        latency_s=np.zeros(n),
        tokens=np.zeros(n),
        parse_ok=np.ones(n, bool),
        sample_ids=ids,
        meta={"adapter_sha256": sha, "format": "sam"},
    )


def test_two_adapters_are_never_pooled_under_one_name():
    sets = pool(
        [
            _set("llm", "sha256:aaaa1111", ["a"]),
            _set("llm", "sha256:bbbb2222", ["a"]),
            _set("llm", "sha256:aaaa1111", ["b"]),
        ]
    )
    assert [(s.name, len(s.sample_ids)) for s in sets] == [
        ("llm (aaaa1111, sam)", 2),
        ("llm (bbbb2222, sam)", 1),
    ]
    with pytest.raises(SamllmError, match="predicted twice"):
        pool([_set("cv", None, ["a"]), _set("cv", None, ["a"])])
    assert (
        json.dumps([s.name for s in pool([_set("cv", None, ["a"]), _set("ca", None, ["a"])])])
        == '["cv", "ca"]'
    )


def test_crafted_prediction_rows_are_a_message(synthetic_recording, tmp_path, capsys):
    from mcap.writer import Writer

    path = tmp_path / "crafted.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        w.add_metadata("samllm.replay", {"predictor": "cv"})
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/samllm/prediction", "json", sid)
        rows = [{"eval": {"pred_x": [1, 2]}, "true_intention": "left"}]
        w.add_message(cid, 1, json.dumps({"predictions": rows}).encode(), 1)
        w.finish()
    assert run("evaluate", str(path)) == 2
    err = capsys.readouterr().err
    assert "crafted.mcap" in err and "rows are not samllm's" in err and "Traceback" not in err
