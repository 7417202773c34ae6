"""Path confinement and inputs never overwritten: crafted recording ids, outputs onto inputs, user files."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from samllm.cli.main import main
from samllm.store import save_mcap, save_parquet


def run(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


def tree_hash(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize("rid", ["../../escaped", "..", "/tmp/abs", "a/b", ".hidden", "", "x" * 65, "a..b"])
def test_a_crafted_recording_id_is_refused_and_nothing_outside_is_touched(
    synthetic_recording, tmp_path, capsys, rid
):
    work = tmp_path / "work"
    conv = work / "in" / "01"
    save_parquet(synthetic_recording, conv)
    meta = json.loads((conv / "recording.json").read_text())
    (conv / "recording.json").write_text(json.dumps(dict(meta, recording_id=rid)))
    (tmp_path / "escaped").mkdir()
    (tmp_path / "escaped" / "keep.txt").write_text("mine")
    before = tree_hash(tmp_path)
    assert run("convert", str(conv), str(work / "out" / "a")) == 2
    err = capsys.readouterr().err
    assert "is not a safe id" in err and "Traceback" not in err
    after = tree_hash(tmp_path)
    assert after == before


def test_a_non_string_recording_id_is_refused(synthetic_recording, tmp_path, capsys):
    conv = tmp_path / "in" / "01"
    save_parquet(synthetic_recording, conv)
    meta = json.loads((conv / "recording.json").read_text())
    (conv / "recording.json").write_text(json.dumps(dict(meta, recording_id=["x"])))
    assert run("info", str(conv)) == 2
    assert "is not a safe id" in capsys.readouterr().err


def test_convert_never_overwrites_its_input(synthetic_recording, tmp_path, capsys):
    bags = tmp_path / "bags"
    mcap = save_mcap(synthetic_recording, bags / "01.mcap")
    folder = save_parquet(synthetic_recording, tmp_path / "conv" / "01")
    before = tree_hash(tmp_path)
    assert run("convert", str(mcap), str(bags)) == 2  # would overwrite bags/01.mcap
    assert run("convert", str(folder), str(tmp_path / "conv")) == 2  # would replace conv/01 itself
    assert run("convert", str(folder), str(folder / "out")) == 2  # inside the input folder
    err = capsys.readouterr().err
    assert err.count("would overwrite or lie inside the input") == 3
    assert tree_hash(tmp_path) == before


def test_user_files_in_an_output_folder_are_never_deleted(synthetic_recording, tmp_path, capsys):
    out = tmp_path / "out"
    src = save_mcap(synthetic_recording, tmp_path / "in.mcap")
    (out / "01").mkdir(parents=True)
    (out / "01" / "notes.txt").write_text("my notes")
    assert run("convert", str(src), str(out)) == 2
    assert "holds files samllm did not write (notes.txt)" in capsys.readouterr().err
    assert (out / "01" / "notes.txt").read_text() == "my notes"
    shutil.rmtree(out / "01")
    (out / "01.mcap").mkdir()
    assert run("convert", str(src), str(out), "--to", "mcap") == 2
    assert "is a folder" in capsys.readouterr().err
    (out / "01.mcap").rmdir()
    assert run("convert", str(src), str(out)) == 0
    assert run("convert", str(src), str(out)) == 0  # replacing its own earlier output is fine


def test_a_failing_mcap_leaves_the_previous_pair_not_a_new_folder_beside_an_old_mcap(
    synthetic_recording, tmp_path, capsys, monkeypatch
):
    import samllm.store.mcap_writer as mcap_writer

    src = save_parquet(synthetic_recording, tmp_path / "in" / "01")
    out = tmp_path / "out"
    assert run("convert", str(src), str(out)) == 0
    before = tree_hash(out)
    # A second conversion of a different recording into the same OUTDIR fails while writing the MCAP.
    meta = json.loads((src / "recording.json").read_text())
    (src / "recording.json").write_text(json.dumps(dict(meta, weekday="Wed")))

    def boom(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(mcap_writer, "write_recording_channels", boom)
    assert run("convert", str(src), str(out)) == 2
    assert "no space left on device" in capsys.readouterr().err
    assert tree_hash(out) == before  # the old folder and MCAP, unchanged, and no temporaries
    assert sorted(p.name for p in out.iterdir()) == ["01", "01.mcap"]


def test_outdir_mcap_being_a_folder_is_refused_before_anything_is_written(
    synthetic_recording, tmp_path, capsys
):
    src = save_parquet(synthetic_recording, tmp_path / "in" / "01")
    out = tmp_path / "out"
    (out / "01.mcap").mkdir(parents=True)
    assert run("convert", str(src), str(out)) == 2
    assert "is a folder" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["01.mcap"]


def test_replay_and_predict_never_replace_their_input(synthetic_recording, tmp_path, capsys):
    """`replay x.mcap x.mcap` (or a hard link of it) and `predict ds -o ds/samples.parquet` used to exit 0 and
    replace the input; `export lcllm ds ds/samples.parquet` replaced the dataset's table with JSON."""
    import os

    mcap = save_mcap(synthetic_recording, tmp_path / "x.mcap")
    os.link(mcap, tmp_path / "hard.mcap")
    assert run("dataset", str(mcap), str(tmp_path / "ds")) == 0
    before = tree_hash(tmp_path)
    assert run("replay", str(mcap), str(mcap), "--predictor", "cv", "--limit", "2") == 2
    assert run("replay", str(mcap), str(tmp_path / "hard.mcap"), "--predictor", "cv", "--limit", "2") == 2
    samples = tmp_path / "ds" / "samples.parquet"
    assert run("predict", str(tmp_path / "ds"), "-p", "cv", "-o", str(samples)) == 2
    assert run("export", "lcllm", str(tmp_path / "ds"), str(samples)) == 2
    err = capsys.readouterr().err
    assert err.count("would overwrite or lie inside the input") == 4 and "Traceback" not in err
    assert tree_hash(tmp_path) == before


def test_a_device_or_fifo_is_never_an_output(synthetic_recording, tmp_path, capsys):
    """`replay x.mcap /dev/null` as root replaced the device node with a 12 MB file; a FIFO the same."""
    import os
    import stat

    mcap = save_mcap(synthetic_recording, tmp_path / "x.mcap")
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    assert run("replay", str(mcap), str(fifo), "--predictor", "cv", "--limit", "2") == 2
    assert run("replay", str(mcap), os.devnull, "--predictor", "cv", "--limit", "2") == 2
    assert run("layout", "--out", os.devnull) == 2
    err = capsys.readouterr().err
    assert "is a FIFO; samllm writes only regular files" in err and "is a character device" in err
    assert stat.S_ISFIFO(fifo.stat().st_mode) and stat.S_ISCHR(os.stat(os.devnull).st_mode)


def test_convert_never_replaces_files_it_did_not_write(synthetic_recording, tmp_path, capsys):
    """A user's OUTDIR/01/tracks.parquet or OUTDIR/01.mcap (same names as samllm's, other contents) was
    replaced without a word; `convert IN /` wrote /01/."""
    src = save_mcap(synthetic_recording, tmp_path / "in" / "01.mcap")
    (tmp_path / "a" / "01").mkdir(parents=True)
    (tmp_path / "a" / "01" / "tracks.parquet").write_text("mine")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "01.mcap").write_text("mine too")
    before = tree_hash(tmp_path)
    assert run("convert", str(src), str(tmp_path / "a")) == 2
    assert run("convert", str(src), str(tmp_path / "b"), "--to", "mcap") == 2
    assert run("convert", str(src), "/", "--to", "mcap") == 2
    err = capsys.readouterr().err
    assert "a/01 exists and is not a recording samllm wrote" in err
    assert "b/01.mcap exists and is not an MCAP samllm wrote" in err and "is the filesystem root" in err
    assert tree_hash(tmp_path) == before and not Path("/01.mcap").exists()
    assert (
        run("convert", str(src), str(tmp_path / "c")) == 0
        and run("convert", str(src), str(tmp_path / "c")) == 0
    )


def test_dataset_never_deletes_a_user_file_inside_jsonl(synthetic_recording, tmp_path, capsys):
    src = save_mcap(synthetic_recording, tmp_path / "01.mcap")
    assert run("dataset", str(src), str(tmp_path / "ds")) == 0
    note = tmp_path / "ds" / "jsonl" / "sam" / "notes.txt"
    note.write_text("mine")
    assert run("dataset", str(src), str(tmp_path / "ds")) == 2
    assert "holds files samllm did not write (jsonl/sam/notes.txt)" in capsys.readouterr().err
    assert note.read_text() == "mine"
    note.unlink()
    assert run("dataset", str(src), str(tmp_path / "ds")) == 0  # its own files are replaced as before
