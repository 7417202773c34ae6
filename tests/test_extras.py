"""A missing optional part names the extra and how to install it, never a bare import error."""

from __future__ import annotations

import importlib.util

import pytest

from samllm import extras
from samllm.errors import SamllmError


def _hide(monkeypatch, *names):
    real = importlib.util.find_spec

    def find_spec(name, *a, **k):
        return None if name.split(".")[0] in names else real(name, *a, **k)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    monkeypatch.setattr(extras, "find_spec", find_spec)


def test_require_names_the_extra_the_missing_module_and_the_install(monkeypatch):
    _hide(monkeypatch, "safetensors")
    assert extras.missing("llm") == ["safetensors"]
    with pytest.raises(extras.MissingExtra) as exc:
        extras.require("llm", "loading an adapter")
    msg = str(exc.value)
    assert "loading an adapter needs samllm's 'llm' extra (safetensors not installed)" in msg
    assert "pip install -e '.[llm]'" in msg and "samllm[llm]" not in msg


def test_replay_without_the_llm_extra_blames_the_extra(monkeypatch, tmp_path):
    """Not `adapter_model.safetensors: not a readable safetensors file (No module named 'safetensors')`."""
    from samllm.finetune.adapter import read_meta, verify_adapter
    from samllm.predictors.llm import default_adapter

    folder = default_adapter(None)
    meta = read_meta(folder)
    _hide(monkeypatch, "safetensors")
    with pytest.raises(extras.MissingExtra, match="loading an adapter needs samllm's 'llm' extra"):
        verify_adapter(folder, meta)


def test_to_pandas_without_pandas_says_so(monkeypatch):
    from samllm.converters import highd
    from samllm.embedded_sample import sample_dir

    rec = highd.read_recording(highd.find_recordings(sample_dir())[0])
    _hide(monkeypatch, "pandas")
    with pytest.raises(SamllmError, match="to_pandas needs pandas.*pip install pandas"):
        rec.to_pandas()
