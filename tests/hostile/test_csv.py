"""Hostile highD CSV files: bounded work and a one-line message naming the file, never a traceback."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import pytest

from samllm.cli.main import main
from tests.highd_fixture import write_tiny


def run(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


def _tiny(tmp_path: Path) -> Path:
    return write_tiny(tmp_path / "raw")


def _edit(path: Path, fn) -> None:
    path.write_bytes(fn(path.read_bytes()))


CASES = {
    "spaces around a header name": (
        "07_tracks.csv",
        lambda b: b.replace(b"frame,id,", b" frame ,id,", 1),
        "has spaces around it",
    ),
    "huge header": ("07_tracks.csv", lambda b: b"x," * 200_000 + b"\n" + b, "header line longer than"),
    "CR-only line ends": ("07_tracks.csv", lambda b: b.replace(b"\n", b"\r"), "without a line end"),
    "NUL in header": ("07_tracks.csv", lambda b: b.replace(b"frame", b"fr\x00me", 1), "NUL byte"),
    "recordingMeta field over 131072 characters": (
        "07_recordingMeta.csv",
        lambda b: b.replace(b"Tue", b'"' + b"T" * 200_000 + b'"'),
        "larger than",
    ),
    "recordingMeta id disagrees with the prefix": (
        "07_recordingMeta.csv",
        lambda b: b.replace(b"\n7,", b"\n8,"),
        "id is 8 but the files are named 07_",
    ),
    "frameRate 0": (
        "07_recordingMeta.csv",
        lambda b: b.replace(b"\n7,25,", b"\n7,0,"),
        "frame rate must be in",
    ),
    "frameRate 1e6": (
        "07_recordingMeta.csv",
        lambda b: b.replace(b"\n7,25,", b"\n7,1e6,"),
        "frame rate must be in",
    ),
    "non-UTF-8 recordingMeta": (
        "07_recordingMeta.csv",
        lambda b: b.replace(b"Tue", b"\xff\xfe"),
        "not UTF-8",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_hostile_highd_files_give_exit_2_and_a_message(tmp_path, capsys, case):
    name, fn, message = CASES[case]
    prefix = _tiny(tmp_path)
    _edit(prefix.parent / name, fn)
    for args in (("convert", str(prefix), str(tmp_path / "out")), ("info", str(prefix), "--check")):
        code = run(*args)
        err = capsys.readouterr().err
        assert code == 2 and message in err and name in err and "Traceback" not in err, (args, err)
    assert not (tmp_path / "out").exists()


def test_a_gzip_bomb_stops_at_the_limit(tmp_path, capsys, monkeypatch):
    prefix = _tiny(tmp_path)
    tracks = prefix.parent / "07_tracks.csv"
    data = tracks.read_bytes()
    with gzip.open(prefix.parent / "07_tracks.csv.gz", "wb") as fh:
        fh.write(data + b"\n" * 2_000_000)  # ~2 MB inflated from a few KB
    tracks.unlink()
    monkeypatch.setenv("SAMLLM_MAX_DECOMPRESSED_BYTES", "1000000")
    assert run("convert", str(prefix), str(tmp_path / "out")) == 2
    err = capsys.readouterr().err
    assert "decompresses to more than 1000000 bytes" in err and "SAMLLM_MAX_DECOMPRESSED_BYTES" in err


def test_a_truncated_gzip_file(tmp_path, capsys):
    prefix = _tiny(tmp_path)
    tracks = prefix.parent / "07_tracks.csv"
    raw = gzip.compress(tracks.read_bytes() * 50)
    (prefix.parent / "07_tracks.csv.gz").write_bytes(raw[: len(raw) // 2])
    tracks.unlink()
    assert run("convert", str(prefix), str(tmp_path / "out")) == 2
    assert "damaged gzip file" in capsys.readouterr().err
    shutil.rmtree(tmp_path / "raw")
