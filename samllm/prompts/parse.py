"""Strict parser of answer texts (grammar: schemas/answer_grammar.md) and trajectory reconstruction.

The parser never guesses: any departure from the grammar gives `ok=False` with a `reason` naming the
line and what was expected. Whitespace at the ends of the text and of each line, and inside the point
list and the parameter list, is free; everything else is exact.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from samllm import sam
from samllm.prompts.formats import format_names, get_format
from samllm.prompts.render import INTENTION_LABELS
from samllm.timegrid import DEFAULT as DEFAULT_GRID
from samllm.timegrid import TimeGrid
from samllm.vocab import SAM_PARAMS

_NUM = r"-?\d+(?:\.\d+)?"
_POINT_RE = re.compile(rf"\(\s*({_NUM})\s*,\s*({_NUM})\s*\)")
_POINTS_RE = re.compile(
    rf"^\[\s*(?:\(\s*{_NUM}\s*,\s*{_NUM}\s*\)\s*(?:,\s*\(\s*{_NUM}\s*,\s*{_NUM}\s*\)\s*)*)?\]$"
)
_SAM_RE = re.compile(rf"^W=\s*({_NUM})\s*,\s*D=\s*({_NUM})\s*,\s*v0=\s*({_NUM})\s*,\s*dvx=\s*({_NUM})$")
_INTENTION_RE = re.compile(r'^- Intention: "(\d+): ([^"]*)"$')


@dataclass
class ParsedAnswer:
    """What an answer text says.

    Attributes:
        ok: True when the text follows the grammar.
        reason: why not (None when ok).
        format: the answer format it was parsed as.
        intention: 0 keep, 1 left, 2 right (None when not parsed).
        points: (k, 2) target-frame (x, y) in m at `point_times`, for point answers.
        point_times: (k,) s after the reference time (the grid's answer times: 1..4 s, or 0.2..4.0 s by
            default), for point answers.
        sam_params: {"W", "D", "v0", "dvx"} (m, s, m/s, m/s) for SAM answers.
        features / behavior: the two thought lines; thought: the whole thought block.
    """

    ok: bool
    reason: str | None = None
    format: str | None = None
    intention: int | None = None
    points: np.ndarray | None = None
    point_times: np.ndarray | None = None
    sam_params: dict | None = None
    thought: str | None = None
    features: str | None = None
    behavior: str | None = None


def answer_times(n_points: int, grid: TimeGrid | None = None) -> np.ndarray:
    """Times (s after the reference time) of the answer points on `grid` (default: 1, 2, 3, 4 for 4 points,
    0.2 .. 4.0 for 20)."""
    return (grid or DEFAULT_GRID).answer_times(n_points)


def _fail(fmt: str, reason: str) -> ParsedAnswer:
    return ParsedAnswer(ok=False, reason=reason, format=fmt)


class _Malformed(Exception):
    """A departure from the grammar; the message is the ParsedAnswer's reason."""


def _expect(lines: list[str], i: int, prefix: str, what: str) -> str:
    """The rest of line i after `prefix`; raises _Malformed when the line is missing or differs."""
    if i >= len(lines):
        raise _Malformed(f"line {i + 1}: expected {what}, the text ends")
    if not lines[i].startswith(prefix):
        raise _Malformed(f"line {i + 1}: expected {what}, found {lines[i][:60]!r}")
    return lines[i][len(prefix) :]


def parse_answer(
    text: str, fmt: str, require_thought: bool = True, grid: TimeGrid | None = None
) -> ParsedAnswer:
    """Parse an assistant answer in format `fmt` (one of FORMATS).

    Args:
        text: the generated text (ends trimmed; CRLF accepted).
        fmt: the answer format expected.
        require_thought: when False, the text may start at "Final Answer:".
        grid: the time grid the answer was written for (its points lie at grid.answer_times); default 4 s.
    """
    if fmt not in format_names():
        return _fail(fmt, f"unknown format {fmt!r}; formats are {', '.join(format_names())}")
    spec = get_format(fmt)
    if text is None or not text.strip():
        return _fail(fmt, "empty answer")
    lines = [ln.rstrip() for ln in text.strip().replace("\r\n", "\n").split("\n")]
    try:
        out, i = _thought(lines, require_thought)
        out.format = fmt
        intention = out.intention = _intention(lines, i)
        if i + 2 >= len(lines):
            raise _Malformed(f"line {i + 3}: expected the trajectory or SAM line, the text ends")
        body, line_no = lines[i + 2], i + 3
        if i + 3 < len(lines):
            raise _Malformed(f"line {i + 4}: unexpected text after the answer: {lines[i + 3][:60]!r}")
        if spec.sam and intention in (1, 2):
            out.sam_params = _sam_params(body, line_no, fmt)
        else:
            out.points = _points(body, line_no, fmt, spec.n_points)
            out.point_times = answer_times(spec.n_points, grid)
    except _Malformed as e:
        return _fail(fmt, str(e))
    return out


def _thought(lines: list[str], require_thought: bool) -> tuple[ParsedAnswer, int]:
    """(an ok ParsedAnswer holding the thought lines, the index of the 'Final Answer:' line)."""
    if not (lines[0] == "Thought:" or require_thought):
        return ParsedAnswer(ok=True), 0
    _expect(lines, 0, "Thought:", "'Thought:'")
    if lines[0] != "Thought:":
        raise _Malformed(f"line 1: expected exactly 'Thought:', found {lines[0][:60]!r}")
    features = _expect(lines, 1, "- Notable features: ", "'- Notable features: ...'")
    behavior = _expect(lines, 2, "- Potential behavior: ", "'- Potential behavior: ...'")
    return ParsedAnswer(ok=True, thought="\n".join(lines[0:3]), features=features, behavior=behavior), 3


def _intention(lines: list[str], i: int) -> int:
    """The intention of the 'Final Answer:' block starting at line index i, its label checked."""
    if i >= len(lines) or lines[i] != "Final Answer:":
        found = lines[i][:60] if i < len(lines) else "the end of the text"
        raise _Malformed(f"line {i + 1}: expected 'Final Answer:', found {found!r}")
    if i + 1 >= len(lines):
        raise _Malformed(f"line {i + 2}: expected '- Intention: \"k: label\"', the text ends")
    m = _INTENTION_RE.match(lines[i + 1])
    if not m:
        raise _Malformed(f"line {i + 2}: expected '- Intention: \"k: label\"', found {lines[i + 1][:60]!r}")
    intention = int(m.group(1))
    if intention not in INTENTION_LABELS:
        raise _Malformed(f"line {i + 2}: intention {intention} is not 0, 1 or 2")
    if m.group(2) != INTENTION_LABELS[intention]:
        raise _Malformed(
            f"line {i + 2}: label {m.group(2)!r} does not match intention {intention} "
            f"({INTENTION_LABELS[intention]!r})"
        )
    return intention


def _sam_params(body: str, line_no: int, fmt: str) -> dict[str, float]:
    """{"W", "D", "v0", "dvx"} of a '- SAM: "..."' line (line number line_no, 1-based)."""
    if not (body.startswith('- SAM: "') and body.endswith('"')):
        raise _Malformed(
            f"line {line_no}: a lane change in format {fmt} needs "
            f"'- SAM: \"W=.., D=.., v0=.., dvx=..\"', found {body[:60]!r}"
        )
    sm = _SAM_RE.match(body[len('- SAM: "') : -1].strip())
    if not sm:
        raise _Malformed(
            f"line {line_no}: SAM parameters must read 'W=<num>, D=<num>, v0=<num>, dvx=<num>', "
            f"found {body[:80]!r}"
        )
    params = dict(zip(SAM_PARAMS, (float(g) for g in sm.groups()), strict=True))
    if params["D"] <= 0:
        raise _Malformed(f"line {line_no}: D must be positive, got {params['D']}")
    return params


def _points(body: str, line_no: int, fmt: str, want: int) -> np.ndarray:
    """(want, 2) points of a '- Trajectory: "[(x,y), ...]"' line (line number line_no, 1-based)."""
    if not (body.startswith('- Trajectory: "') and body.endswith('"')):
        raise _Malformed(f"line {line_no}: expected '- Trajectory: \"[(x,y), ...]\"', found {body[:60]!r}")
    inner = body[len('- Trajectory: "') : -1].strip()
    if not _POINTS_RE.match(inner):
        raise _Malformed(
            f"line {line_no}: the trajectory must be a list '[(x,y), ...]' of numbers, found {inner[:80]!r}"
        )
    pts = np.array([[float(a), float(b)] for a, b in _POINT_RE.findall(inner)], dtype=np.float64)
    pts = pts.reshape(-1, 2)
    if len(pts) != want:
        raise _Malformed(f"line {line_no}: format {fmt} needs {want} points, found {len(pts)}")
    return pts


def absolute_points(parsed: ParsedAnswer, vx0: float, ax0: float = 0.0) -> np.ndarray | None:
    """The answer points in the target frame (m): as written, or for offset formats with their baseline
    added back to x: vx0 * t (CV_OFFSET_FORMATS), vx0 * t + ax0 * t^2 / 2 (CA_OFFSET_FORMATS, ax0 clipped as
    the `ca` baseline does). vx0 in m/s, ax0 in m/s^2, both along the target frame's x at t = 0."""
    if parsed.points is None:
        return None
    pts = np.array(parsed.points, dtype=np.float64)
    if parsed.format is not None and parsed.point_times is not None:
        pts[:, 0] += get_format(parsed.format).baseline_x(vx0, ax0, parsed.point_times)
    return pts


def trajectory_at(
    parsed: ParsedAnswer,
    times: np.ndarray,
    vx0: float,
    model: str = sam.DEFAULT_MODEL,
    ax0: float = 0.0,
) -> np.ndarray:
    """(n, 2) target-frame (x, y) in m at `times` (s after the reference time).

    SAM answers are evaluated with `samllm.sam` (model `model`, speed vx0 m/s along x at t = 0). Point
    answers (made absolute by `absolute_points` with vx0 and ax0, m/s^2) are interpolated linearly from
    (0, 0) at t = 0 through the points and extrapolated beyond the last one with the last segment's
    velocity.

    Raises:
        ValueError: the answer did not parse.
    """
    if not parsed.ok:
        raise ValueError(f"cannot rebuild a trajectory from a malformed answer: {parsed.reason}")
    times = np.asarray(times, dtype=np.float64)
    if parsed.sam_params is not None:
        p = np.array([[parsed.sam_params[k] for k in SAM_PARAMS]])
        x, y = sam.evaluate(model, p, times, vx0)
        return np.column_stack([x[0], y[0]])
    points = absolute_points(parsed, vx0, ax0)
    if points is None or parsed.point_times is None:
        raise ValueError("a parsed answer without SAM parameters holds points")
    tk = np.r_[0.0, parsed.point_times]
    pk = np.vstack([[0.0, 0.0], points])
    out = np.column_stack([np.interp(times, tk, pk[:, 0]), np.interp(times, tk, pk[:, 1])])
    beyond = times > tk[-1]
    if beyond.any():
        vel = (pk[-1] - pk[-2]) / (tk[-1] - tk[-2])
        out[beyond] = pk[-1] + (times[beyond, None] - tk[-1]) * vel
    return out
