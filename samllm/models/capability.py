"""What this CPU can run in bfloat16, found by probing once per process (not by guessing from its name).

Three facts, each cached:
- `cpu_bf16_runs()`: a plain bfloat16 matmul runs (torch has portable kernels for it, so on any x86 CPU
  it does; on an AVX2-only CPU they are emulated and about 2x slower than float32: 744 vs 320 us for
  576x1536 at 8 rows on a 2-core AMD EPYC, AVX2).
- `cpu_bf16_packable()`: oneDNN's bfloat16 weight reorder and linear run (samllm.models.packing). They
  need AVX-512 (BW, VL, DQ) or AVX-NE-CONVERT: on an AVX2-only CPU torch raises `mkldnn_reorder_linear_weight:
  bf16 path needs the cpu support avx_ne_convert or avx512bw, ...`.
- `cpu_bf16_native()`: the CPU has native bf16 arithmetic (AVX-512 BF16 or AMX flags) and the probe above
  succeeds; only then is bfloat16 faster than float32, so only then does `dtype auto` pick it.

`SAMLLM_CPU_BF16=emulated` declares the CPU an AVX2-only one (bf16 runs, nothing native, nothing packable),
`SAMLLM_CPU_BF16=none` declares bf16 unusable altogether: with either, an AVX-512 machine takes the paths an
AVX2 machine takes, so the portable paths are tested wherever the tests run (CI does it once more with
torch's and oneDNN's kernels limited to AVX2 too).
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

from samllm.errors import SamllmError

#: The switch that declares bf16 less capable than the CPU is: "emulated" or "none" (unset: probe).
ENV = "SAMLLM_CPU_BF16"
_LEVELS = ("none", "emulated")


def declared() -> str | None:
    """The level `SAMLLM_CPU_BF16` declares ("none" or "emulated"), or None when unset (probe the CPU).

    Raises:
        SamllmError: a value other than none, emulated or empty.
    """
    raw = os.environ.get(ENV, "").strip().lower()
    if not raw:
        return None
    if raw not in _LEVELS:
        raise SamllmError(f"{ENV}={raw!r}: expected one of {', '.join(_LEVELS)} (or unset to probe the CPU)")
    return raw


@functools.cache
def _flags() -> frozenset[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return frozenset()
    for line in text.splitlines():
        if line.startswith(("flags", "Features")):
            return frozenset(line.split(":", 1)[1].split())
    return frozenset()


@functools.cache
def _probe_runs() -> bool:
    import torch

    try:
        w = torch.ones(16, 32, dtype=torch.bfloat16)
        x = torch.ones(4, 32, dtype=torch.bfloat16)
        return bool(torch.nn.functional.linear(x, w).float().eq(32.0).all())
    except RuntimeError:
        return False


@functools.cache
def _probe_packable() -> bool:
    import torch

    mkldnn = getattr(torch.ops, "mkldnn", None)
    if not (
        torch.backends.mkldnn.is_available()
        and hasattr(mkldnn, "_reorder_linear_weight")
        and hasattr(mkldnn, "_linear_pointwise")
    ):
        return False
    try:
        with torch.inference_mode():
            w = torch.ones(16, 32, dtype=torch.bfloat16)
            packed = torch.ops.mkldnn._reorder_linear_weight(w, 4)
            y = torch.ops.mkldnn._linear_pointwise(
                torch.ones(4, 32, dtype=torch.bfloat16), packed, None, "none", [], ""
            )
        return bool(y.float().eq(32.0).all())
    except RuntimeError:  # the CPU lacks the instructions oneDNN's bf16 path needs
        return False


def cpu_bf16_runs() -> bool:
    """A bfloat16 matmul runs on this CPU (natively or emulated)."""
    return declared() != "none" and _probe_runs()


def cpu_bf16_packable() -> bool:
    """oneDNN's prepacked bfloat16 linear runs on this CPU (see samllm.models.packing)."""
    return declared() is None and _probe_packable()


def cpu_bf16_native() -> bool:
    """The CPU has native bf16 arithmetic (AVX-512 BF16 or AMX), where bf16 is 1.4-1.9x cheaper than float32,
    and oneDNN's bf16 path runs on it."""
    return declared() is None and bool({"avx512_bf16", "amx_bf16"} & _flags()) and _probe_packable()


def describe() -> dict[str, object]:
    """The CPU's kind for benchmark tables and adapter cards: vector flags, torch's kernel level, bf16."""
    import torch

    wanted = ("avx2", "avx512f", "avx512bw", "avx512_bf16", "amx_bf16", "avx_ne_convert", "avx512_vnni")
    return {
        "flags": [f for f in wanted if f in _flags()],
        "torch_capability": torch.backends.cpu.get_cpu_capability(),
        "bf16": "native" if cpu_bf16_native() else "emulated" if cpu_bf16_runs() else "none",
        "declared": declared(),
    }


def check_cpu_dtype(dtype) -> str | None:
    """Refuse a CPU dtype this CPU cannot run; returns a warning line where it runs but slowly.

    Raises:
        SamllmError: bfloat16 asked for where it is declared unusable.
    """
    import torch

    if dtype is not torch.bfloat16:
        return None
    if not cpu_bf16_runs():
        raise SamllmError(
            f"dtype bfloat16 is not usable on this CPU ({ENV}={declared()} or no bf16 kernels): use --dtype "
            "float32 or auto"
        )
    if not cpu_bf16_native():
        return (
            "bfloat16 on this CPU is emulated (no AVX-512 BF16/AMX): about 2x slower than float32, which "
            "--dtype auto picks here"
        )
    return None
