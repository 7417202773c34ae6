"""Answer formats as data: one `AnswerFormat` per format, registered once, read by rendering, parsing,
the decoding grammar, fine-tuning, adapter checks, the dataset writer, the schema and the CLI choices.

A new format is its registration (`register_format(AnswerFormat(...))`): its answers are written from the
sample's truth (4- or 20-point answer columns; SAM parameters for lane changes when `sam`), its system
prompt is generated from the same fields, and datasets gain an `answer_<name>` column.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from samllm import schema
from samllm.errors import SamllmError

#: m/s^2. The constant-acceleration baseline's clip of the measured acceleration (a single spike would
#: otherwise throw a 4 s extrapolation off by tens of metres); `ca` and the `sam_ca` format share it.
CA_MAX_ABS_ACCEL = 4.0
#: Answer-point columns of the sample row per point count (the truth a point answer is written from).
POINT_COLUMNS = {4: ("ans4_x", "ans4_y"), 20: ("ans20_x", "ans20_y")}


@dataclass(frozen=True)
class AnswerFormat:
    """How one answer format writes a sample's future.

    Attributes:
        name: the format's name (CLI `--format`, JSONL folder, `answer_<name>` column).
        version: bumped whenever its prompt or answer text changes (adapters record the version they learned).
        n_points: trajectory points of a point answer (4 or 20: the sample's answer columns).
        sam: lane changes are answered with the 4 SAM parameters instead of points.
        cv_offset: point answers give x as the offset from constant velocity (x - vx * t), y as is.
        ca_offset: point answers give x as the offset from constant acceleration
            (x - vx * t - ax * t^2 / 2, ax clipped to +-CA_MAX_ABS_ACCEL as the `ca` baseline does), y as is.
        max_new_tokens: generation budget of one answer.
        description: one line for the schema and `--help`.
    """

    name: str
    version: int
    n_points: int
    sam: bool
    cv_offset: bool = False
    ca_offset: bool = False
    max_new_tokens: int = 256
    description: str = ""

    def __post_init__(self) -> None:
        if self.n_points not in POINT_COLUMNS:
            raise SamllmError(
                f"answer format {self.name!r}: n_points must be one of {sorted(POINT_COLUMNS)} "
                "(the sample's answer columns)"
            )
        if self.cv_offset and self.ca_offset:
            raise SamllmError(f"answer format {self.name!r}: cv_offset and ca_offset exclude each other")
        if not self.name.isidentifier():
            raise SamllmError(f"answer format name {self.name!r} must be an identifier (it names a column)")

    def baseline_x(self, vx: float, ax: float, t: np.ndarray) -> np.ndarray:
        """x (m, target frame) of this format's baseline at times `t` (s): what the written x is an offset
        from (zeros for absolute formats). vx in m/s, ax in m/s^2 (clipped like the `ca` baseline)."""
        t = np.asarray(t, dtype=np.float64)
        if self.cv_offset:
            return float(vx) * t
        if self.ca_offset:
            a = float(np.clip(ax, -CA_MAX_ABS_ACCEL, CA_MAX_ABS_ACCEL))
            return float(vx) * t + 0.5 * a * t**2
        return np.zeros_like(t)


_FORMATS: dict[str, AnswerFormat] = {}


def register_format(fmt: AnswerFormat, replace: bool = False) -> None:
    """Add an answer format.

    Raises:
        SamllmError: the name is taken (unless `replace`).
    """
    if fmt.name in _FORMATS and not replace:
        raise SamllmError(f"answer format {fmt.name!r} is registered already")
    _FORMATS[fmt.name] = fmt


def unregister_format(name: str) -> None:
    _FORMATS.pop(name, None)


def format_names() -> tuple[str, ...]:
    """The registered formats, built-in ones first."""
    return tuple(_FORMATS)


def get_format(name: str) -> AnswerFormat:
    """The format named `name`.

    Raises:
        SamllmError: no such format (naming the known ones).
    """
    fmt = _FORMATS.get(name)
    if fmt is None:
        raise SamllmError(f"unknown answer format {name!r}; formats are {', '.join(_FORMATS)}")
    return fmt


for _f in (
    AnswerFormat("sam", 1, 4, sam=True, description="SAM-LLM hybrid: 4 points (keep lane) or SAM parameters"),
    AnswerFormat("lc4", 1, 4, sam=False, description="LC-LLM 4-point trajectory"),
    AnswerFormat("lc20", 1, 20, sam=False, max_new_tokens=512, description="LC-LLM 20-point trajectory"),
    AnswerFormat(
        "sam_cv",
        1,
        4,
        sam=True,
        cv_offset=True,
        description="SAM-LLM hybrid, keep-lane x as the offset from constant velocity",
    ),
    AnswerFormat(
        "sam_ca",
        1,
        4,
        sam=True,
        ca_offset=True,
        description="SAM-LLM hybrid, keep-lane x as the offset from constant acceleration",
    ),
):
    register_format(_f)

#: The built-in formats (format_names() also lists registered ones).
BUILTIN = format_names()


def _answer_fields(defined: set[str]) -> list[dict[str, Any]]:
    """`answer_<name>` fields of the samples table for formats registered beyond the built-in ones (which the
    schema file spells out): optional nullable strings, like theirs."""
    return [
        {
            "name": f"answer_{n}",
            "type": "string",
            "unit": None,
            "nullable": True,
            "optional": True,
            "future": True,
            "description": f"Assistant message, answer format {n}: {get_format(n).description}",
        }
        for n in format_names()
        if f"answer_{n}" not in defined
    ]


schema.add_fields("samples", _answer_fields)
