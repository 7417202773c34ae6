"""Inputs that used to end in a traceback: now exit 2 with a one-line message naming the file."""

from __future__ import annotations

import json
import os
import shutil

import pytest

from samllm.cli.main import main
from samllm.store import save_mcap, save_parquet
from tests.highd_fixture import write_tiny


def run(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


@pytest.mark.parametrize(
    "kind,what", [("truncated", "truncated or damaged"), ("empty", "empty file"), ("magic", "bad magic")]
)
def test_broken_mcap_files(synthetic_recording, tmp_path, capsys, kind, what):
    data = save_mcap(synthetic_recording, tmp_path / "ok.mcap").read_bytes()
    bad = tmp_path / f"{kind}.mcap"
    bad.write_bytes({"truncated": data[: len(data) // 2], "empty": b"", "magic": b"XXXX" + data[4:]}[kind])
    for args in (
        ("info", str(bad)),
        ("convert", str(bad), str(tmp_path / "o")),
        ("replay", str(bad), str(tmp_path / "r.mcap"), "--predictor", "cv"),
    ):
        assert run(*args) == 2, args
        err = capsys.readouterr().err
        assert what in err and str(bad) in err and "Traceback" not in err, err


def test_evaluate_against_a_file_that_is_not_parquet(tmp_path, capsys):
    (tmp_path / "p.parquet").write_text("hello")
    assert run("evaluate", str(tmp_path / "p.parquet"), "--against", str(tmp_path / "p.parquet")) == 2
    assert "p.parquet" in capsys.readouterr().err


@pytest.mark.parametrize(
    "col,value,what",
    [
        (2, "1e308", "not plausible"),
        (4, "0", "must be positive"),
        (4, "-4", "must be positive"),
        (6, "1e5", "not plausible"),
    ],
)
def test_implausible_highd_values(tmp_path, capsys, col, value, what):
    prefix = write_tiny(tmp_path / "raw")
    path = prefix.parent / "07_tracks.csv"
    lines = path.read_text().splitlines()
    parts = lines[1].split(",")
    parts[col] = value
    lines[1] = ",".join(parts)
    path.write_text("\n".join(lines) + "\n")
    assert run("convert", str(prefix), str(tmp_path / "o")) == 2
    err = capsys.readouterr().err
    assert what in err and "07_tracks.csv:2" in err


@pytest.mark.parametrize("rate", [0, 1e-6, 1e-300, 1e6])
def test_frame_rate_out_of_range_in_a_converted_recording(synthetic_recording, tmp_path, capsys, rate):
    """0, and rates inside (0, 1000] but tiny (1e-300 made every MCAP time overflow: struct.error)."""
    conv = save_parquet(synthetic_recording, tmp_path / "01")
    meta = json.loads((conv / "recording.json").read_text())
    (conv / "recording.json").write_text(json.dumps(dict(meta, frame_rate=rate)))
    assert run("info", str(conv)) == 2
    assert run("convert", str(conv), str(tmp_path / "out")) == 2
    err = capsys.readouterr().err
    assert "frame_rate: frame rate must be in [0.1, 1000] Hz" in err and "Traceback" not in err


def _highd_copy(tmp_path):
    import gzip
    import shutil

    from samllm.embedded_sample import sample_dir

    d = tmp_path / "raw"
    d.mkdir()
    for p in sample_dir().glob("01_*"):
        if p.name.endswith(".csv.gz"):
            with gzip.open(p, "rb") as src, open(d / p.name.removesuffix(".gz"), "wb") as dst:
                shutil.copyfileobj(src, dst)
    return d


def _edit_meta(d, old: str, new: str) -> None:
    p = d / "01_recordingMeta.csv"
    lines = p.read_text().split("\n")
    assert old in lines[1]
    lines[1] = lines[1].replace(old, new, 1)
    p.write_text("\n".join(lines))


@pytest.mark.parametrize(
    "old,new,what",
    [
        ("1,25.0,0,", "inf,25.0,0,", "column 'id': 'inf' is not a finite number"),
        ("1,25.0,0,", "1,25.0,1e400,", "column 'locationId': '1e400' is not a finite number"),
        (",606,", ",1e400,", "column 'numVehicles': '1e400' is not a finite number"),
        (",606,", ",60.5,", "column 'numVehicles': '60.5' is not an integer"),
        ("1,25.0,", "1,1e-300,", "column 'frameRate': frame rate must be in [0.1, 1000] Hz"),
    ],
)
def test_recording_meta_numbers_that_overflowed(tmp_path, capsys, old, new, what):
    d = _highd_copy(tmp_path)
    _edit_meta(d, old, new)
    assert run("info", str(d / "01"), "--check") == 2
    err = capsys.readouterr().err
    assert "01_recordingMeta.csv:2, " + what in err and "Traceback" not in err


@pytest.mark.parametrize(
    "field,value,what",
    [
        (2, b"1\xff2", "01_tracks.csv:8, column 'x': '1\ufffd2' is not UTF-8 text"),
        (0, b"5\xff", "01_tracks.csv:8, column 'frame': '5\ufffd' is not UTF-8 text"),
        (1, b"0", "01_tracks.csv:8, column 'id': vehicle id 0 is outside 1..2147483647"),
    ],
)
def test_tracks_cells_that_gave_tracebacks_or_silent_errors(tmp_path, capsys, field, value, what):
    d = _highd_copy(tmp_path)
    p = d / "01_tracks.csv"
    lines = p.read_bytes().split(b"\n")
    cells = lines[7].split(b",")
    cells[field] = value
    lines[7] = b",".join(cells)
    p.write_bytes(b"\n".join(lines))
    assert run("info", str(d / "01"), "--check") == 2
    err = capsys.readouterr().err
    assert what in err and "Traceback" not in err


def test_every_frame_negative_is_refused_not_a_struct_error(tmp_path, capsys):
    import csv

    d = _highd_copy(tmp_path)
    for name, cols in (("01_tracks.csv", ["frame"]), ("01_tracksMeta.csv", ["initialFrame", "finalFrame"])):
        rows = list(csv.reader(open(d / name)))
        for c in cols:
            k = rows[0].index(c)
            for r in rows[1:]:
                if r:
                    r[k] = str(int(r[k]) - 5000)
        with open(d / name, "w", newline="") as fh:
            csv.writer(fh).writerows(rows)
    assert run("info", str(d / "01"), "--check") == 2
    assert run("convert", str(d / "01"), str(tmp_path / "out")) == 2
    err = capsys.readouterr().err
    assert "01_tracks.csv:2, column 'frame': frame -4999 is outside 1..2147483647" in err
    assert "Traceback" not in err and not (tmp_path / "out" / "01.mcap").exists()


@pytest.mark.slow  # > 5 s (the durations list of a full run)
def test_replay_with_an_mlp_model_file(tmp_path, capsys, synthetic_prefix):
    ds = tmp_path / "ds"
    assert run("dataset", str(synthetic_prefix), str(ds)) == 0
    model = tmp_path / "mlp.safetensors"
    assert (
        run(
            "predict",
            str(ds),
            "--predictor",
            "mlp",
            "--split",
            "test",
            "--out",
            str(tmp_path / "p.parquet"),
            "--save-mlp",
            str(model),
        )
        == 0
    )
    assert (
        run(
            "replay",
            str(synthetic_prefix),
            str(tmp_path / "r.mcap"),
            "--predictor",
            "mlp",
            "--mlp-model",
            str(model),
            "--limit",
            "10",
        )
        == 0
    )
    assert run("replay", str(synthetic_prefix), str(tmp_path / "r2.mcap"), "--predictor", "mlp") == 2
    assert "--mlp-model" in capsys.readouterr().err
    shutil.rmtree(ds)


def test_a_full_disk_is_a_message(synthetic_prefix, tmp_path, capsys, monkeypatch):
    import errno

    import samllm.store.parquet as parquet

    def full(*args, **kwargs):
        raise OSError(
            errno.ENOSPC, "No space left on device", str(tmp_path / "out" / "01" / "tracks.parquet")
        )

    monkeypatch.setattr(parquet.pq, "write_table", full)
    assert run("convert", str(synthetic_prefix), str(tmp_path / "out")) == 2
    err = capsys.readouterr().err
    assert "no space left on device: " in err and "tracks.parquet" in err and "Traceback" not in err
    assert not (tmp_path / "out" / "01").exists()


def test_nan_positions_in_a_converted_recording_are_refused(synthetic_recording, tmp_path, capsys):
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    conv = save_parquet(synthetic_recording, tmp_path / "01")
    t = pq.read_table(conv / "tracks.parquet")
    x = t.column("x").to_numpy().copy()
    x[5:8] = np.nan
    pq.write_table(t.set_column(t.schema.get_field_index("x"), "x", pa.array(x)), conv / "tracks.parquet")
    # refused by the reader (convert wrote 628 MCAP messages with a bare NaN, which JSON cannot hold)
    for args in (("info", str(conv), "--check"), ("convert", str(conv), str(tmp_path / "o"))):
        assert run(*args) == 2, args
        err = capsys.readouterr().err
        assert "tracks: row 5: x is nan" in err and str(conv) in err, err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def _rewrite_mcap(good, out, change):
    """`good` rewritten message by message; `change(topic, obj)` returns the new JSON object, or None to
    drop the message."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(good, "rb") as src, open(out, "wb") as dst:
        reader = make_reader(src)
        w = Writer(dst)
        w.start()
        schemas: dict = {}
        channels: dict = {}
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        for sch, ch, msg in reader.iter_messages(log_time_order=False):
            if sch.id not in schemas:
                schemas[sch.id] = w.register_schema(sch.name, sch.encoding, sch.data)
            if ch.id not in channels:
                channels[ch.id] = w.register_channel(ch.topic, ch.message_encoding, schemas[sch.id])
            new = change(ch.topic, json.loads(msg.data))
            if new is not None:
                w.add_message(channels[ch.id], msg.log_time, json.dumps(new).encode(), msg.publish_time)
        w.finish()
    return out


def _tracks_frame(value):
    def change(topic, obj):
        if topic == "/tracks":
            obj["frame"] = value
        return obj

    return change


def _lanes(fn):
    def change(topic, obj):
        if topic == "/lanes":
            obj["lanes"] = fn(obj["lanes"])
        return obj

    return change


def _ragged(lanes):
    lanes[0]["left_marking_x"] = lanes[0]["left_marking_x"][:1]
    return lanes


@pytest.mark.parametrize(
    "change,what",
    [
        (_tracks_frame(None), "/tracks message 0: 'frame' must be an integer in [0, 2^31), got 'None'"),
        (_tracks_frame("a"), "/tracks message 0: 'frame' must be an integer"),
        (_tracks_frame(3000000000), "got '3000000000'"),
        (_lanes(lambda lanes: []), "lanes"),
        (_lanes(_ragged), "lanes: row 0: left marking has 1 x and"),
        (lambda topic, obj: None if topic == "/tracks" else obj, "tracks: no rows"),
    ],
)
def test_crafted_mcap_channels_are_a_message(synthetic_recording, tmp_path, capsys, change, what):
    """Frames null / "a" / 3e9 (TypeError, OverflowError), empty or ragged /lanes (KeyError, ValueError), no
    /tracks messages (IndexError): each is refused with the file named, by every reader."""
    good = save_mcap(synthetic_recording, tmp_path / "ok.mcap")
    bad = _rewrite_mcap(good, tmp_path / "bad.mcap", change)
    for args in (
        ("info", str(bad), "--check"),
        ("convert", str(bad), str(tmp_path / "o")),
        ("replay", str(bad), str(tmp_path / "r.mcap"), "--predictor", "cv"),
    ):
        assert run(*args) == 2, args
        err = capsys.readouterr().err
        assert what in err and str(bad) in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_a_zero_row_converted_recording_is_a_message(synthetic_recording, tmp_path, capsys):
    import pyarrow.parquet as pq

    conv = save_parquet(synthetic_recording, tmp_path / "01")
    t = pq.read_table(conv / "tracks.parquet")
    pq.write_table(t.slice(0, 0), conv / "tracks.parquet")
    assert run("info", str(conv)) == 2
    assert "tracks: no rows" in capsys.readouterr().err


def _nan_x(topic, obj):
    if topic == "/tracks" and obj.get("agents"):
        obj["agents"][0]["x"] = float("nan")  # json.dumps writes the bare token NaN
    return obj


def test_nan_tokens_in_mcap_tracks_are_refused(synthetic_recording, tmp_path, capsys):
    good = save_mcap(synthetic_recording, tmp_path / "ok.mcap")
    bad = _rewrite_mcap(good, tmp_path / "bad.mcap", _nan_x)
    for args in (("info", str(bad), "--check"), ("convert", str(bad), str(tmp_path / "o"))):
        assert run(*args) == 2, args
        err = capsys.readouterr().err
        assert ("x is nan" in err or "NaN is not a JSON number" in err) and str(bad) in err, err
        assert "Traceback" not in err


def test_an_mcap_without_summary_is_read_with_crc_checks(synthetic_recording, tmp_path, capsys):
    """A file without a summary section (so without chunk indexes) used to be read by mcap's fallback reader
    with no CRC check: a changed digit converted and replayed with exit 0."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, IndexType, Writer

    good = save_mcap(synthetic_recording, tmp_path / "ok.mcap")
    plain = tmp_path / "plain.mcap"
    with open(good, "rb") as src, open(plain, "wb") as dst:
        reader = make_reader(src)
        w = Writer(
            dst, compression=CompressionType.NONE, index_types=IndexType.NONE, use_summary_offsets=False
        )
        w.start()
        w_schemas: dict = {}
        w_channels: dict = {}
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        for sch, ch, msg in reader.iter_messages(log_time_order=False):
            if sch.id not in w_schemas:
                w_schemas[sch.id] = w.register_schema(sch.name, sch.encoding, sch.data)
            if ch.id not in w_channels:
                w_channels[ch.id] = w.register_channel(ch.topic, ch.message_encoding, w_schemas[sch.id])
            w.add_message(w_channels[ch.id], msg.log_time, msg.data, msg.publish_time)
        w.finish()
    assert run("info", str(plain)) == 0, capsys.readouterr()  # intact: read front to back
    capsys.readouterr()
    data = bytearray(plain.read_bytes())
    i = data.index(b'"x":') + 4
    j = i + next(k for k, c in enumerate(data[i:]) if chr(c).isdigit())
    data[j] = ord("9") if data[j] != ord("9") else ord("1")  # one digit of one position, same length
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    for args in (("info", str(bad)), ("convert", str(bad), str(tmp_path / "o"))):
        assert run(*args) == 2, args
        err = capsys.readouterr().err
        assert "crc" in err.lower() and str(bad) in err and "Traceback" not in err, err


@pytest.mark.parametrize(
    "content,what",
    [
        (b"[" * 100_000 + b"]" * 100_000, "JSON nested too deeply"),
        (b'{"schema_version": "\xff"}', "not UTF-8 text (byte 0xff"),
        (b'{"schema_version": NaN}', "NaN is not a JSON number"),
    ],
)
def test_hostile_recording_json(synthetic_recording, tmp_path, capsys, content, what):
    conv = save_parquet(synthetic_recording, tmp_path / "01")
    (conv / "recording.json").write_bytes(content)
    assert run("info", str(conv)) == 2
    err = capsys.readouterr().err
    assert what in err and "recording.json" in err and "Traceback" not in err, err


def test_two_recording_records_are_refused(synthetic_recording, tmp_path, capsys):
    from mcap.reader import make_reader
    from mcap.writer import Writer

    good = save_mcap(synthetic_recording, tmp_path / "ok.mcap")
    bad = tmp_path / "two.mcap"
    with open(good, "rb") as src, open(bad, "wb") as dst:
        reader = make_reader(src)
        w = Writer(dst)
        w.start()
        ids: dict = {}
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
            if m.name == "samllm.recording":
                w.add_metadata(m.name, {**m.metadata, "location_id": "99"})
        for sch, ch, msg in reader.iter_messages(log_time_order=False):
            if ch.id not in ids:
                ids[ch.id] = w.register_channel(
                    ch.topic, ch.message_encoding, w.register_schema(sch.name, sch.encoding, sch.data)
                )
            w.add_message(ids[ch.id], msg.log_time, msg.data, msg.publish_time)
        w.finish()
    assert run("info", str(bad)) == 2
    err = capsys.readouterr().err
    assert "two 'samllm.recording' metadata records" in err and str(bad) in err


@pytest.mark.parametrize(
    "old,new",
    [
        ("8.50;12.25;16.00;19.75,22.75;26.50;30.25;34.00", "22.75;26.50;30.25;34.00,8.50;12.25;16.00;19.75"),
        (
            "8.50;12.25;16.00;19.75,22.75;26.50;30.25;34.00",
            "108.50;112.25;116.00;119.75,122.75;126.5;130.2;134.0",
        ),
    ],
    ids=["swapped", "off the road"],
)
def test_lane_markings_that_miss_the_traffic_are_an_error(tmp_path, capsys, old, new):
    """Markings swapped between the carriageways or shifted off the road: every row on no lane, 0 samples,
    and `info --check` said ok."""
    d = _highd_copy(tmp_path)
    _edit_meta(d, old, new)
    assert run("info", str(d / "01"), "--check") == 1
    assert "of the vehicle states lie on no lane of the road" in capsys.readouterr().out


def test_tables_that_are_not_parquet_and_a_junk_tokenizer(synthetic_prefix, tmp_path, capsys):
    """`export lcllm` of a CSV, `predict` on a samples.parquet that is text, `dataset --tokenizer` at a folder
    or a junk file: ArrowInvalid / transformers' OSError tracebacks before; now exit 2 naming the file, and
    the dataset is not written."""
    csv = tmp_path / "x.csv"
    csv.write_text("a,b\n1,2\n")
    assert run("export", "lcllm", str(csv), str(tmp_path / "out.json")) == 2
    assert f"{csv}: not a samples table" in capsys.readouterr().err
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "samples.parquet").write_text("junk")
    assert run("predict", str(ds), "-p", "cv", "-o", str(tmp_path / "p.parquet")) == 2
    assert "samples.parquet: not a samples table" in capsys.readouterr().err
    junk = tmp_path / "tok.json"
    junk.write_text("junk")
    for tok in (tmp_path, junk):
        assert run("dataset", str(synthetic_prefix), str(tmp_path / "d"), "--tokenizer", str(tok)) == 2
        err = capsys.readouterr().err
        assert f"{tok}: --tokenizer: not a tokenizer.json or a tokenizer folder" in err
        assert "Traceback" not in err
        assert not (tmp_path / "d").exists()


def test_a_highd_csv_with_quoted_header_names_is_read(tmp_path, capsys):
    """`"frame","id",...` is a valid CSV header (pyarrow reads it); it was refused as missing every column."""
    import re

    d = _highd_copy(tmp_path)
    assert run("info", str(d / "01"), "--json") == 0
    plain = json.loads(capsys.readouterr().out)
    p = d / "01_tracks.csv"
    lines = p.read_text().split("\n")
    lines[0] = re.sub(r"([A-Za-z_]+)", r'"\1"', lines[0])
    p.write_text("\n".join(lines))
    assert run("info", str(d / "01"), "--json") == 0
    assert json.loads(capsys.readouterr().out) == plain


def test_evaluate_on_crafted_rows(tmp_path, capsys):
    """A samples table whose sample_id is an object or whose intention is 2**70 (TypeError/OverflowError
    inside evaluate before): exit 2 naming the file and the column."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from samllm.predictors.base import Prediction
    from samllm.predictors.table import write_predictions

    preds = [
        Prediction(
            sample_id="a",
            intention=0,
            probs=None,
            representation="points",
            sam_params=None,
            points=None,
            traj_t=np.array([0.0, 4.0]),
            traj_xy=np.array([[0.0, 0.0], [100.0, 0.0]]),
        )
    ]
    write_predictions(tmp_path / "p.parquet", preds, "cv", {"predictor": "cv"})
    gt = {"gt_t": [[1.0, 2.0]], "gt_x": [[1.0, 2.0]], "gt_y": [[0.0, 0.0]]}
    for table, what in (
        ({"sample_id": [{"x": 1}], "intention": [0], **gt}, "column 'sample_id' holds struct"),
        ({"sample_id": ["a"], "intention": pa.array([2.0**70]), **gt}, "column 'intention' holds double"),
        ({"sample_id": ["a"], "intention": [7], **gt}, "column 'intention' holds 7"),
    ):
        ds = tmp_path / "ds"
        ds.mkdir(exist_ok=True)
        pq.write_table(pa.table(table), ds / "samples.parquet")
        assert run("evaluate", str(tmp_path / "p.parquet"), "--against", str(ds)) == 2
        err = capsys.readouterr().err
        assert what in err and "samples.parquet" in err and "Traceback" not in err, err


def test_a_full_disk_names_the_output(tmp_path, capsys, monkeypatch):
    """write() raises ENOSPC/EFBIG without a file name: the message said only 'no space left on device'."""
    import errno

    import pyarrow as pa
    import pyarrow.parquet as pq
    from llm_fixtures import sample_rows

    import samllm.predictors.table as table

    rows = sample_rows(3)
    for r in rows:
        r["split"] = "test"
    pq.write_table(pa.Table.from_pylist(rows), tmp_path / "samples.parquet")
    for code, words in ((errno.ENOSPC, "no space left on device"), (errno.EFBIG, "file too large")):

        def full(*args, code=code, **kwargs):
            raise OSError(code, os.strerror(code))

        monkeypatch.setattr(table.pq, "write_table", full)
        out = tmp_path / "p.parquet"
        assert run("predict", str(tmp_path), "-p", "cv", "-o", str(out)) == 2
        err = capsys.readouterr().err
        assert f"{words}: {out}" in err and "Traceback" not in err, err
        assert not out.exists() and not list(tmp_path.glob(".p.parquet*"))


def test_long_lane_markings_are_drawn_through_bounded_points(synthetic_recording):
    """The scene is re-sent every frame: a 2M-point marking made ~35 GB of /scene JSON. Markings are drawn
    through at most MAX_SCENE_MARKING_POINTS points in all, ends kept; the lanes table keeps every point."""
    import numpy as np
    import pyarrow as pa

    from samllm import foxglove

    lanes = synthetic_recording.lanes
    n = 10_000  # the most a marking may hold (Recording.validated)
    xs = np.linspace(0.0, 400.0, n).tolist()
    for side in ("left", "right"):
        for axis, values in (("x", xs), ("y", [1.5 if side == "left" else -2.0] * n)):
            col = f"{side}_marking_{axis}"
            lanes = lanes.set_column(
                lanes.schema.get_field_index(col),
                col,
                pa.array([values] * lanes.num_rows, lanes.schema.field(col).type),
            )
    text = foxglove.lane_entity_template(lanes)
    assert text.count('"x":') <= foxglove.MAX_SCENE_MARKING_POINTS
    assert '"x":0.000' in text and '"x":400.000' in text


def test_a_gzip_with_trailing_garbage_is_read_as_gzip_reads_it(tmp_path, capsys):
    """gzip ignores bytes after the last member (with a warning); Python's gzip and pyarrow refused the
    file ('Not a gzipped file'). A truncated member is still an error."""
    import gzip
    import shutil as sh

    from samllm.embedded_sample import sample_dir

    d = tmp_path / "g"
    d.mkdir()
    for p in sample_dir().glob("01_*.csv.gz"):
        sh.copy(p, d / p.name)
    assert run("info", str(d / "01"), "--json") == 0
    plain = json.loads(capsys.readouterr().out)
    tracks = d / "01_tracks.csv.gz"
    good = tracks.read_bytes()
    tracks.write_bytes(good + b"garbage\x00\x01")
    assert run("info", str(d / "01"), "--json") == 0
    out = capsys.readouterr()
    assert json.loads(out.out) == plain and "trailing bytes after the gzip data were ignored" in out.err
    # two members (what `cat a.gz b.gz` makes) are one stream, as for gzip
    head, tail = gzip.decompress(good).split(b"\n", 1)[0] + b"\n", gzip.decompress(good).split(b"\n", 1)[1]
    tracks.write_bytes(gzip.compress(head) + gzip.compress(tail))
    assert run("info", str(d / "01"), "--json") == 0
    assert json.loads(capsys.readouterr().out) == plain
    tracks.write_bytes(good[: len(good) // 2])
    assert run("info", str(d / "01")) == 2
    assert "damaged gzip file" in capsys.readouterr().err
