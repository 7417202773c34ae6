"""What the CPU can run in bfloat16: probed, declared by SAMLLM_CPU_BF16, used by dtype auto and packing."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from samllm.errors import SamllmError  # noqa: E402
from samllm.models import capability  # noqa: E402
from samllm.models.config import resolve_dtype  # noqa: E402


def test_the_probe_agrees_with_the_instructions_onednn_needs():
    """oneDNN's bf16 reorder needs AVX-512 BW+VL+DQ or AVX-NE-CONVERT: the probe must say no without them
    (the AVX2 machine where `make test` failed) and yes with them, not guess from a name."""
    flags = capability._flags()
    if not flags:
        pytest.skip("no CPU flags readable here")
    needs = {"avx512bw", "avx512vl", "avx512dq"} <= flags or "avx_ne_convert" in flags
    if capability.declared() is None:
        assert capability.cpu_bf16_packable() == (needs and torch.backends.mkldnn.is_available())
        if not needs:
            assert not capability.cpu_bf16_native()
            assert resolve_dtype("auto", "cpu") is torch.float32


@pytest.mark.parametrize("level", ["emulated", "none"])
def test_a_declared_cpu_takes_the_portable_paths(monkeypatch, level):
    monkeypatch.setenv(capability.ENV, level)
    assert capability.declared() == level
    assert not capability.cpu_bf16_native() and not capability.cpu_bf16_packable()
    assert resolve_dtype("auto", "cpu") is torch.float32
    assert capability.describe()["bf16"] == ("emulated" if level == "emulated" else "none")


def test_bfloat16_asked_for_where_unusable_is_refused_with_the_reason(monkeypatch):
    monkeypatch.setenv(capability.ENV, "none")
    with pytest.raises(SamllmError, match="bfloat16 is not usable on this CPU.*float32"):
        resolve_dtype("bfloat16", "cpu")
    assert resolve_dtype("float32", "cpu") is torch.float32


def test_emulated_bfloat16_runs_with_a_warning(monkeypatch, caplog):
    monkeypatch.setenv(capability.ENV, "emulated")
    with caplog.at_level("WARNING", logger="samllm.models"):
        assert resolve_dtype("bfloat16", "cpu") is torch.bfloat16
    assert "emulated" in caplog.text and "float32" in caplog.text


def test_a_bad_declaration_names_the_variable(monkeypatch):
    monkeypatch.setenv(capability.ENV, "avx9000")
    with pytest.raises(SamllmError, match="SAMLLM_CPU_BF16='avx9000'"):
        capability.declared()


def test_describe_names_the_cpu_kind():
    d = capability.describe()
    assert d["torch_capability"] in ("DEFAULT", "AVX2", "AVX512", "ZVECTOR", "VSX", "SVE256", "SVE128")
    assert d["bf16"] in ("native", "emulated", "none")
