"""Compressed MCAP chunks are decompressed within a limit: a zstd/lz4 bomb or a lying chunk is refused."""

from __future__ import annotations

from pathlib import Path

import pytest

from samllm.cli.main import main
from samllm.store import save_mcap
from tests.hostile.generate import mcap_bomb as _bomb
from tests.hostile.generate import mcap_records as _records
from tests.hostile.generate import write_mcap_records as _rewrite


def run(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


@pytest.fixture()
def good(synthetic_recording, tmp_path) -> Path:
    return save_mcap(synthetic_recording, tmp_path / "good.mcap", scene=False)


def test_an_unchanged_rewrite_still_reads(good, tmp_path):
    from samllm.store.mcap_reader import read_mcap

    _rewrite(_records(good), tmp_path / "plain.mcap")
    assert read_mcap(tmp_path / "plain.mcap").tracks.num_rows == read_mcap(good).tracks.num_rows


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_chunk_inflating_past_the_limit_is_refused(good, tmp_path, capsys, monkeypatch, compression):
    bomb = _bomb(good, tmp_path / "bomb.mcap", compression, inflate=8 << 20)
    assert bomb.stat().st_size < 1 << 20
    genuine = sum(r.uncompressed_size for r in _records(good) if type(r).__name__ == "Chunk")
    monkeypatch.setenv("SAMLLM_MAX_DECOMPRESSED_BYTES", str(genuine + (4 << 20)))
    assert run("info", str(good)) == 0
    assert run("info", str(bomb)) == 2
    err = capsys.readouterr().err
    assert "decompression limit" in err and "SAMLLM_MAX_DECOMPRESSED_BYTES" in err and "bomb.mcap" in err
    assert "Traceback" not in err
    monkeypatch.setenv("SAMLLM_MAX_DECOMPRESSED_BYTES", str(64 << 20))
    assert run("info", str(bomb)) == 0  # genuine data under a raised limit still reads


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_chunk_holding_more_than_it_declares_is_refused(good, tmp_path, capsys, compression):
    bomb = _bomb(good, tmp_path / "liar.mcap", compression, inflate=8 << 20, declare=1000)
    assert run("info", str(bomb)) == 2
    err = capsys.readouterr().err
    assert "declares 1000 bytes but holds more" in err and "Traceback" not in err
    assert "SAMLLM_MAX_DECOMPRESSED_BYTES" not in err  # a lying chunk is damage, not a limit to raise


def test_evaluate_and_convert_refuse_the_bomb_too(good, tmp_path, capsys, monkeypatch):
    bomb = _bomb(good, tmp_path / "bomb.mcap", "zstd", inflate=8 << 20)
    genuine = sum(r.uncompressed_size for r in _records(good) if type(r).__name__ == "Chunk")
    monkeypatch.setenv("SAMLLM_MAX_DECOMPRESSED_BYTES", str(genuine + (4 << 20)))
    assert run("convert", str(bomb), str(tmp_path / "out")) == 2
    assert run("evaluate", str(bomb)) == 2
    err = capsys.readouterr().err
    assert err.count("decompression limit") == 2 and "Traceback" not in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
