"""Click parameter types with ranges, so a bad number is exit 2 with the allowed range before any work
(never an allocation of GiBs for `--every 1e-6`, never NaN slipping through a comparison)."""

from __future__ import annotations

import math
from pathlib import Path

import click


class Finite(click.FloatRange):
    """A finite float in [lo, hi] (open ends with min_open / max_open); NaN and inf are refused."""

    def convert(self, value, param, ctx):
        rv = click.FLOAT.convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return super().convert(rv, param, ctx)


def between(lo: float | None, hi: float | None, min_open: bool = False, max_open: bool = False) -> Finite:
    return Finite(lo, hi, min_open=min_open, max_open=max_open)


def count(lo: int = 1, hi: int = 10**9) -> click.IntRange:
    return click.IntRange(lo, hi)


SEED = click.IntRange(0, 2**32 - 1)
THREADS = click.IntRange(1, 1024)
BATCH = click.IntRange(1, 4096)


#: The name that stands for the embedded sample (two simulated highD-format recordings) where no file or
#: folder of that name is in the working directory: `samllm convert sample out/` works from a wheel too.
SAMPLE_NAME = "sample"


class InputPath(click.Path):
    """An input path; `sample` (or `sample/01`, ...) is the embedded sample when nothing of that name is in
    the working directory (a source checkout has it there; an installed wheel has it as package data)."""

    def __init__(self) -> None:
        super().__init__(path_type=Path)

    def convert(self, value, param, ctx):
        path = super().convert(value, param, ctx)
        parts = Path(path).parts
        if parts and parts[0] == SAMPLE_NAME and not Path(parts[0]).exists():
            from samllm.embedded_sample import sample_dir

            return sample_dir().joinpath(*parts[1:])
        return path


INPUT = InputPath()
