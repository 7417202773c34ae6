"""Parquet and MCAP outputs: lossless round trips, schema metadata, CRC validation, channel schemas, the
independent TypeScript reader."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import jsonschema
import pyarrow.parquet as pq
import pytest

from samllm import schema
from samllm.errors import SourceError
from samllm.store import load_recording, read_mcap, read_parquet, save_mcap, save_parquet

JS_DIR = Path(__file__).resolve().parents[1] / "js"


@pytest.fixture(scope="module")
def written(synthetic_recording, tmp_path_factory):
    out = tmp_path_factory.mktemp("written")
    save_parquet(synthetic_recording, out / "01")
    save_mcap(synthetic_recording, out / "01.mcap")
    return out


def test_parquet_round_trip_is_lossless(synthetic_recording, written):
    back = read_parquet(written / "01")
    assert back.equals(synthetic_recording)
    assert back.tracks.schema.equals(synthetic_recording.tracks.schema)


def test_mcap_round_trip_is_lossless(synthetic_recording, written):
    back = read_mcap(written / "01.mcap")
    assert back.meta == synthetic_recording.meta
    assert back.tracks.equals(synthetic_recording.tracks)
    assert back.agents.equals(synthetic_recording.agents)
    assert back.lanes.equals(synthetic_recording.lanes)
    assert load_recording(written / "01.mcap").equals(back)


def test_recordings_of_schema_v1_are_still_read_and_unknown_versions_refused(written, tmp_path):
    # v2 changed only the samples table: a v1 recording reads as it is.
    shutil.copytree(written / "01", tmp_path / "01")
    meta_path = tmp_path / "01" / "recording.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps(dict(meta, schema_version=1)))
    assert read_parquet(tmp_path / "01").tracks.num_rows > 0
    meta_path.write_text(json.dumps(dict(meta, schema_version=99)))
    refused = "written with unified schema v99, this samllm reads v1, v2, v3, v4"
    with pytest.raises(SourceError, match=refused):
        read_parquet(tmp_path / "01")


def test_parquet_files_carry_units_and_zstd(written):
    f = pq.ParquetFile(written / "01" / "tracks.parquet")
    meta = f.schema_arrow.metadata
    assert meta[b"samllm.schema_version"] == str(schema.version()).encode() == b"5"
    units = json.loads(meta[b"samllm.units"])
    assert units["x"] == "m" and units["vx"] == "m/s" and units["heading"] == "rad" and units["t"] == "s"
    assert f.schema_arrow.field("ax").metadata[b"unit"] == b"m/s^2"
    assert f.metadata.row_group(0).column(0).compression == "ZSTD"
    rec = json.loads((written / "01" / "recording.json").read_text())
    assert rec["schema_version"] == 5 and rec["frame_rate"] == 25.0


def test_mcap_corruption_is_detected(written, tmp_path):
    data = bytearray((written / "01.mcap").read_bytes())
    # Flip bytes in the middle of the data section (inside a compressed chunk).
    mid = len(data) // 2
    data[mid : mid + 8] = bytes(b ^ 0xFF for b in data[mid : mid + 8])
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(SourceError, match="cannot read MCAP file"):
        read_mcap(bad)


def test_truncated_mcap_is_an_error(written, tmp_path):
    data = (written / "01.mcap").read_bytes()
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[: len(data) // 3])
    with pytest.raises(SourceError):
        read_mcap(bad)


def test_parquet_schema_violation_is_reported(written, tmp_path):
    folder = tmp_path / "rec"
    shutil.copytree(written / "01", folder)
    t = pq.read_table(folder / "tracks.parquet").drop_columns(["heading"])
    pq.write_table(t, folder / "tracks.parquet")
    with pytest.raises(SourceError, match="missing required field\\(s\\): heading"):
        read_parquet(folder)


def test_schema_version_mismatch(written, tmp_path):
    folder = tmp_path / "rec"
    shutil.copytree(written / "01", folder)
    meta = json.loads((folder / "recording.json").read_text())
    meta["schema_version"] = 99
    (folder / "recording.json").write_text(json.dumps(meta))
    with pytest.raises(SourceError, match="schema v99"):
        read_parquet(folder)


def _messages(path: Path, topic: str):
    from samllm.store.mcap_reader import open_reader

    with open(path, "rb") as fh:
        reader = open_reader(fh)
        yield from reader.iter_messages(topics=[topic])


def test_mcap_times_and_channel_schemas(written):
    path = written / "01.mcap"
    for topic in ("/tracks", "/scene", "/agents", "/lanes"):
        n = 0
        for sch, ch, msg in _messages(path, topic):
            assert ch.message_encoding == "json" and sch.encoding == "jsonschema"
            data = json.loads(msg.data)
            if n < 50:
                jsonschema.validate(data, json.loads(sch.data))
            stamp = data["timestamp"] if "timestamp" in data else data["deletions"][0]["timestamp"]
            # Foxglove JSON time keys are sec/nsec (not seconds/nanos nor sec/nanosec).
            assert set(stamp) == {"sec", "nsec"}
            assert msg.log_time == msg.publish_time == stamp["sec"] * 1_000_000_000 + stamp["nsec"]
            if topic == "/tracks":
                assert msg.log_time == round(data["t"] * 1e9)
            if topic == "/scene":
                assert sch.name == "foxglove.SceneUpdate"
                for ent in data["entities"]:
                    assert ent["frame_id"] == "map" and set(ent["timestamp"]) == {"sec", "nsec"}
            n += 1
        assert n > 0


def test_scene_cubes_match_tracks(synthetic_recording, written):
    import math

    frame_rows = {}
    for r in synthetic_recording.tracks.to_pylist():
        frame_rows.setdefault(r["frame"], {})[r["agent_id"]] = r
    for k, (_s, _c, msg) in enumerate(_messages(written / "01.mcap", "/scene")):
        if k % 97:
            continue
        data = json.loads(msg.data)
        frame = round(msg.log_time / 1e9 * 25) + 1
        cubes = {int(e["id"].split("/")[1]): e for e in data["entities"] if e["id"].startswith("agent/")}
        assert set(cubes) == set(frame_rows[frame])
        for aid, e in cubes.items():
            r = frame_rows[frame][aid]
            c = e["cubes"][0]
            assert c["pose"]["position"]["x"] == pytest.approx(r["x"], abs=1e-3)
            assert c["pose"]["position"]["y"] == pytest.approx(r["y"], abs=1e-3)
            assert (c["size"]["x"], c["size"]["y"]) == pytest.approx((r["length"], r["width"]), abs=1e-3)
            yaw = 2 * math.atan2(c["pose"]["orientation"]["z"], c["pose"]["orientation"]["w"])
            assert math.cos(yaw - r["heading"]) == pytest.approx(1.0, abs=1e-6)
            assert e["texts"][0]["text"] == f"{aid} L{r['lane_id'] if r['lane_id'] is not None else '-'}"


def test_save_is_atomic_on_failure(synthetic_recording, tmp_path):
    target = tmp_path / "01.mcap"

    def boom(_n):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        save_mcap(synthetic_recording, target, progress=boom)
    assert list(tmp_path.iterdir()) == []


def node_reader_available() -> str | None:
    if shutil.which("node") is None:
        return "node is not installed"
    if not (JS_DIR / "node_modules" / "@mcap" / "core").is_dir():
        return "tests/js/node_modules missing: run `npm ci --prefix tests/js` (make test does)"
    return None


def read_with_node(path: Path, keep: int = 3) -> dict:
    out = subprocess.run(
        ["node", str(JS_DIR / "read_mcap.js"), str(path), str(keep)],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.skipif(node_reader_available() is not None, reason=str(node_reader_available()))
def test_independent_typescript_reader(synthetic_recording, written):
    d = read_with_node(written / "01.mcap")
    topics = {c["topic"]: c for c in d["channels"]}
    assert set(topics) == {"/tracks", "/agents", "/lanes", "/scene"}
    frames = synthetic_recording.tracks.column("frame").unique()
    assert d["counts"]["/tracks"] == d["counts"]["/scene"] == len(frames)
    assert d["statistics"]["messageCount"] == str(sum(d["counts"].values()))
    assert d["chunkCompression"] == ["zstd"] and d["ordered"]
    assert topics["/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert {m["name"] for m in d["metadata"]} >= {"samllm.recording", "samllm.schema"}
    for topic, msgs in d["messages"].items():
        sch = json.loads(topics[topic]["schema"])
        for m in msgs:
            jsonschema.validate(m["data"], sch)
            assert m["logTime"] == m["publishTime"]
    first = d["messages"]["/tracks"][0]["data"]
    rows = [r for r in synthetic_recording.tracks.to_pylist() if r["frame"] == first["frame"]]
    assert [a["agent_id"] for a in first["agents"]] == [r["agent_id"] for r in rows]
    assert first["agents"][0]["x"] == rows[0]["x"]  # exact float text


def test_json_schema_of_tracks_lists_units():
    from samllm.store.channels import TRACKS

    s = json.loads(TRACKS.schema_text(columns=schema.field_names("tracks")))
    assert s["title"] == TRACKS.schema_name == "samllm.TrackFrame"
    props = s["properties"]["agents"]["items"]["properties"]
    assert "[m/s]" in props["vx"]["description"] and props["lane_id"]["type"] == ["integer", "null"]


def test_an_interrupt_during_the_folder_swap_waits_until_the_swap_is_done(tmp_path, monkeypatch):
    """Replacing a folder takes two renames; SIGINT between them lost the previous result (seen in CI)."""
    import os
    import signal

    import samllm.store.atomic as atomic

    target = tmp_path / "out"
    target.mkdir()
    (target / "a").write_text("old")
    real = os.replace
    calls = []

    def replace(src, dst):
        calls.append(dst)
        real(src, dst)
        if len(calls) == 1:  # the old folder has just been moved aside
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(atomic.os, "replace", replace)
    # Python's own SIGINT handler: a shell's background job (nohup ... &) starts with SIGINT ignored
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    with pytest.raises(KeyboardInterrupt):
        with atomic.atomic_dir(target) as tmp:
            (tmp / "a").write_text("new")
    signal.signal(signal.SIGINT, previous)
    monkeypatch.undo()
    assert len(calls) == 2 and (target / "a").read_text() == "new"  # the swap finished, then the interrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary folder left
