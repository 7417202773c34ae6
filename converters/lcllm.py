"""Import LC-LLM's released scenes (Llama-2 chat text, `{"text": ...}` per scene, as a JSON array or JSON
lines) and DRIV-EX's re-release of them (`{"val": [{"data_id", "goal_label", "scenario"}, ...]}`, Llama-3
chat text, LC-LLM's wording lightly corrected) as samllm sample rows, so that `samllm predict`, `finetune`
and `evaluate` work on them unchanged.

What a scene gives and where it goes (wording: samllm.prompts.lcllm; notes: ../shared/reference/lc-llm.md):
- road line -> num_lanes, lane_position, lane_id (1 rightmost, n leftmost, 2 for a three-lane middle;
  null for a four-lane "middle", which does not say which of the two);
- Velocity (km/h) -> vx, vy (m/s); Accelaration (km/h per s, LC-LLM's unit) -> ax, ay (m/s²); ay is null
  when the scene prints ay = -ax (LC-LLM's known defect, counted in the stats as `ay_equals_minus_ax`);
- Type, width, length -> class, width, length; historical positions -> hist_x, hist_y at the nominal
  times hist_t (-2.0 .. 0 every 0.4 s);
- one line per occupied slot -> nb_<slot>_class, nb_<slot>_vx (m/s), nb_<slot>_dist (the stated
  integer metres) and nb_<slot>_dx (that distance signed by the slot; null for the side slots);
- the answer -> intention and the truth at the answer points: ans4_x/ans4_y and gt_t = (1, 2, 3, 4) s with
  gt_x/gt_y (20-point answers also fill ans20_*).
Not given, so null: frame, carriageway, origin_x/y, yaw, neighbour ids, dy and gap. Ids: recording_id is
the file's stem (or --recording-id), agent_id DRIV-EX's `data_id` where the scene has one (unique in the
file), else the scene's 0-based position in the file, t_ins 0. DRIV-EX's `goal_label` is the label its
counterfactual search aims at, not the truth: it is not read (the truth is the answer's Intention).
"""

from __future__ import annotations

import json
import math
import re
from collections import Counter
from collections.abc import Generator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from samllm import schema
from samllm.errors import SourceError
from samllm.prompts import lcllm as words
from samllm.samples.slots import SLOTS, slot_column

NUM = r"-?\d+(?:\.\d+)?"
_NUMBER_WORDS = {w: n for n, w in words.LANE_WORDS.items()}
_POSITIONS = {
    "rightmost": "rightmost",
    "right": "rightmost",
    "leftmost": "leftmost",
    "left": "leftmost",
    "middle": "middle",
    "only": "only",
}
_SLOT_OF = {
    **{name.lower(): slot for slot, name in words.SLOT_NAMES.items()},
    **{name.lower(): slot for name, slot in words.ALIASES.items()},
}
_LINES = {
    "road": re.compile(
        r"^The target vehicle is driving on an? (\w+)-lane highway, (?:located at|in) the (\w+) lane\.$"
    ),
    "target": re.compile(r"^The information (?:of|about) (?:the )?target vehicle is as follows?:$"),
    "velocity": re.compile(rf"^- Velocity ?\(km/h\): vx=({NUM}), vy=({NUM})$"),
    "accel": re.compile(rf"^- Acc[ea]l[ea]ration(?: ?\([^)]*\))?: ax=({NUM}), ay=({NUM})$"),
    "type": re.compile(rf"^- Type: (\w+), with width of ({NUM}) m and length of ({NUM}) m$"),
    "history": re.compile(
        rf"^- Historical position of the last ({NUM}) seconds? \(One point every ({NUM}) ?s\): (\[.*\])$"
    ),
    "neighbours": re.compile(
        r"^The information (?:of|about) its surrounding vehicles \((?:with|within) a range of "
        r"200 ?m\) (?:are|is) listed as follows?:$"
    ),
    "neighbour": re.compile(
        rf"^- ([A-Za-z ]+): an? (\w+) traveling at ({NUM}) km/h of X-axis, with a distance of "
        rf"({NUM}) m\.?$"
    ),
}
_POINT = re.compile(rf"\(\s*({NUM})\s*,\s*({NUM})\s*\)")
_POINTS = re.compile(rf"^\[\s*\(\s*{NUM}\s*,\s*{NUM}\s*\)(?:\s*,\s*\(\s*{NUM}\s*,\s*{NUM}\s*\))*\s*\]$")
_INTENTION = re.compile(r'Intention: "(\d+): ([^"]*)"')
_TRAJECTORY = re.compile(r'Trajectory: "(\[[^"]*\])"')
# The surrounding-vehicles header is not required: a scene without neighbours may leave it out.
REQUIRED = ("road", "target", "velocity", "accel", "type", "history")


class SceneError(ValueError):
    """A scene that does not follow LC-LLM's format (the message says what and where in the scene)."""


@dataclass
class ImportedScenes:
    """Rows parsed from one file and what was noticed on the way."""

    rows: list[dict[str, Any]]
    defects: Counter
    lines: list[int]  # the file line where each scene starts


#: At most this many lanes per carriageway and points per history (a '70000-lane highway' is an error).
MAX_LANES = 16
MAX_HISTORY_POINTS = 1000


def _num(text: str, what: str) -> float:
    """A finite number written in the text (400 digits or 1e400 overflow to inf: refused, not stored)."""
    v = float(text)
    if not math.isfinite(v):
        raise SceneError(f"{what}: {text[:40]!r} is not a finite number")
    return v


def _points(text: str, what: str) -> np.ndarray:
    # counted before the regex: a 22 MB list of points peaked at 2.5 GB before the count was checked
    if text.count("(") > MAX_HISTORY_POINTS:
        raise SceneError(f"{what}: more than {MAX_HISTORY_POINTS} points")
    if not _POINTS.match(text.strip()):
        raise SceneError(f"{what}: expected [(x,y), ...], got {text[:80]!r}")
    pts = np.array([(float(a), float(b)) for a, b in _POINT.findall(text)], dtype=np.float64)
    if pts.size and not np.isfinite(pts).all():
        raise SceneError(f"{what}: a coordinate is not a finite number")
    return pts


_LLAMA3_TURN = re.compile(r"<\|start_header_id\|>(system|user|assistant)<\|end_header_id\|>")
_LLAMA3_EOT = "<|eot_id|>"


def split_record(text: str) -> tuple[str, str]:
    """(scene, answer) of one chat record: Llama-2 (LC-LLM: the scene between <</SYS>> and [/INST], the
    answer after) or Llama-3 (DRIV-EX: the user turn and the assistant turn)."""
    if "<|start_header_id|>" in text:
        return _split_llama3(text)
    i = text.find("<</SYS>>")
    if not text.lstrip().startswith(("<s>[INST]", "[INST]")) or i < 0:
        raise SceneError(
            "not a chat record: expected Llama-2's '<s>[INST] <<SYS>>...<</SYS>>' (LC-LLM) or Llama-3's "
            "'<|start_header_id|>user<|end_header_id|>' turns (DRIV-EX)"
        )
    j = text.find("[/INST]", i)
    if j < 0:
        raise SceneError("no '[/INST]' after the scene")
    # Scene line numbers count from the scene's first line (after the blank line that ends the system block).
    return text[i + len("<</SYS>>") : j].lstrip("\n"), text[j + len("[/INST]") :]


def _split_llama3(text: str) -> tuple[str, str]:
    turns: dict[str, str] = {}
    heads = list(_LLAMA3_TURN.finditer(text))
    for k, m in enumerate(heads):
        role = m.group(1)
        end = heads[k + 1].start() if k + 1 < len(heads) else len(text)
        body = text[m.end() : end]
        if role in turns:
            raise SceneError(f"Llama-3 record: a second {role} turn")
        if role != "assistant" and _LLAMA3_EOT not in body:
            raise SceneError(f"Llama-3 record: the {role} turn is not closed by {_LLAMA3_EOT}")
        turns[role] = body.split(_LLAMA3_EOT, 1)[0]
    for role in ("user", "assistant"):
        if role not in turns:
            raise SceneError(f"Llama-3 record: no {role} turn ('<|start_header_id|>{role}<|end_header_id|>')")
    if heads[0].group(1) == "assistant" or [m.group(1) for m in heads].index("user") > [
        m.group(1) for m in heads
    ].index("assistant"):
        raise SceneError("Llama-3 record: the assistant turn comes before the user turn")
    return turns["user"].lstrip("\n"), turns["assistant"]


def parse_scene(scene: str) -> dict[str, Any]:
    """Sample-row fields of one scene text (see the module docstring); raises SceneError."""
    row: dict[str, Any] = {}
    seen: set[str] = set()
    for k, raw in enumerate(scene.split("\n"), start=1):
        line = raw.strip()
        if not line:
            continue
        for key, rx in _LINES.items():  # noqa: B007 (key is used after the loop)
            m = rx.match(line)
            if m:
                break
        else:
            raise SceneError(f"scene line {k}: not a line of LC-LLM's scene format: {line[:100]!r}")
        if key != "neighbour" and key in seen:
            raise SceneError(f"scene line {k}: a second {key} line")
        if key == "neighbour" and "neighbours" not in seen:
            raise SceneError(f"scene line {k}: a surrounding vehicle before the surrounding-vehicles header")
        seen.add(key)
        try:
            _fill(row, key, m, k)
        except SceneError:
            raise
        except (ValueError, KeyError) as exc:
            raise SceneError(f"scene line {k}: {exc}") from None
    missing = [key for key in REQUIRED if key not in seen]
    if missing:
        raise SceneError(f"scene lacks its {', '.join(missing)} line(s)")
    return row


def _fill(row: dict[str, Any], key: str, m: re.Match, k: int) -> None:
    g = m.groups()
    if key == "road":
        n = _NUMBER_WORDS.get(g[0].lower()) or (int(g[0]) if g[0].isdigit() else None)
        pos = _POSITIONS.get(g[1].lower())
        if n is None or not 1 <= n <= MAX_LANES or pos is None:
            raise SceneError(
                f"scene line {k}: unknown lane count {g[0][:20]!r} (1 to {MAX_LANES}) or lane position "
                f"{g[1]!r}"
            )
        if n == 1:
            pos = "only"
        row["num_lanes"], row["lane_position"] = n, pos
        row["lane_id"] = {"rightmost": 1, "leftmost": n, "only": 1}.get(pos, 2 if n == 3 else None)
    elif key == "velocity":
        what = f"scene line {k}: velocity"
        row["vx"], row["vy"] = _num(g[0], what) / words.KMH, _num(g[1], what) / words.KMH
    elif key == "accel":
        ax, ay = _num(g[0], f"scene line {k}: acceleration"), _num(g[1], f"scene line {k}: acceleration")
        row["ax"] = ax / words.KMH
        row["ay"] = None if (ay == -ax and ax != 0) else ay / words.KMH
    elif key == "type":
        row["class"] = g[0].lower()
        row["width"], row["length"] = (
            _num(g[1], f"scene line {k}: width"),
            _num(g[2], f"scene line {k}: length"),
        )
        if not (row["width"] > 0 and row["length"] > 0):
            raise SceneError(f"scene line {k}: width and length must be positive")
    elif key == "history":
        seconds, step = _num(g[0], f"scene line {k}: history"), _num(g[1], f"scene line {k}: history step")
        pts = _points(g[2], f"scene line {k}: historical positions")
        if not (step > 0 and 0 <= seconds / step < MAX_HISTORY_POINTS):
            raise SceneError(
                f"scene line {k}: {seconds:g} s of history, one point every {step:g} s: need a positive step "
                f"and fewer than {MAX_HISTORY_POINTS} points"
            )
        n = int(round(seconds / step)) + 1
        if len(pts) != n:
            raise SceneError(
                f"scene line {k}: {len(pts)} historical positions, expected {n} "
                f"({seconds:g} s, one every {step:g} s)"
            )
        row["hist_t"] = np.round(np.arange(-(n - 1), 1) * step, 9).tolist()
        row["hist_x"], row["hist_y"] = pts[:, 0].tolist(), pts[:, 1].tolist()
    elif key == "neighbour":
        slot = _SLOT_OF.get(g[0].strip().lower())
        if slot is None:
            raise SceneError(
                f"scene line {k}: unknown slot {g[0]!r}; slots are {', '.join(words.SLOT_NAMES.values())}"
            )
        if row.get(slot_column(slot, "vx")) is not None:
            raise SceneError(f"scene line {k}: slot {g[0]!r} given twice")
        dist = _num(g[3], f"scene line {k}: distance")
        row[slot_column(slot, "class")] = g[1].lower()
        row[slot_column(slot, "vx")] = _num(g[2], f"scene line {k}: speed") / words.KMH
        row[slot_column(slot, "dist")] = dist
        sign = words.SLOT_SIGN[slot]
        row[slot_column(slot, "dx")] = sign * dist if sign else None


def parse_answer(answer: str) -> dict[str, Any]:
    """Intention and truth points of an LC-LLM answer; raises SceneError."""
    m = _INTENTION.search(answer)
    if not m:
        raise SceneError('answer: no Intention: "<k>: <label>" line')
    intention = int(m.group(1))
    if words.INTENTION_LABELS.get(intention) != m.group(2).strip():
        raise SceneError(
            f"answer: intention {m.group(1)!r} with label {m.group(2)!r}; expected one of "
            + ", ".join(f"{k}: {v}" for k, v in words.INTENTION_LABELS.items())
        )
    t = _TRAJECTORY.search(answer, m.end())
    if not t:
        raise SceneError('answer: no Trajectory: "[(x1,y1), ...]" after the intention')
    pts = _points(t.group(1), "answer trajectory")
    out: dict[str, Any] = {"intention": intention}
    if len(pts) == 4:
        four = pts
        out["gt_t"] = [1.0, 2.0, 3.0, 4.0]
    elif len(pts) == 20:
        four = pts[4::5]
        out["ans20_x"], out["ans20_y"] = pts[:, 0].tolist(), pts[:, 1].tolist()
        out["gt_t"] = np.round(np.arange(1, 21) * 0.2, 9).tolist()
    else:
        raise SceneError(f"answer trajectory: {len(pts)} points, expected 4 (one every second) or 20")
    full = pts if len(pts) == 20 else four
    out["ans4_x"], out["ans4_y"] = four[:, 0].tolist(), four[:, 1].tolist()
    out["gt_x"], out["gt_y"] = full[:, 0].tolist(), full[:, 1].tolist()
    return out


def parse_record(text: str) -> dict[str, Any]:
    """Sample-row fields of one whole LC-LLM record (scene and answer)."""
    scene, answer = split_record(text)
    row = parse_scene(scene)
    row.update(parse_answer(answer))
    return row


#: DRIV-EX's release: one object whose keys name splits, each a JSON array of scene objects.
_CONTAINER = re.compile(r'\{\s*"(\w+)"\s*:\s*\[')
_KEY = re.compile(r'"(\w+)"\s*:\s*')


def iter_json_objects(path: Path) -> Iterator[tuple[int, Any]]:
    """(line, object) of every scene in `path`: a JSON array, JSON lines, or DRIV-EX's container
    `{"val": [...]}` (one array per key); SourceError with file:line when malformed."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise SourceError(f"not UTF-8 text (byte {exc.start})", path) from None
    except OSError as exc:
        raise SourceError(f"cannot read: {exc.strerror}", path) from None
    walk = _JsonWalk(text, path)
    p = walk.skip_ws(0)
    if p == walk.n:
        raise SourceError("empty file: expected a JSON array of scenes or JSON lines", path)
    if text[p] == "[":
        p = yield from walk.array(p)
        if walk.skip_ws(p) != walk.n:
            raise SourceError("text after the closing ']'", path, line=walk.line_at(walk.skip_ws(p)))
        return
    if _CONTAINER.match(text, p):
        yield from walk.container(p)
        return
    while p < walk.n:  # JSON lines (or objects one after another)
        start = walk.line_at(p)
        obj, p = walk.value(p)
        yield start, obj
        p = walk.skip_ws(p)


class _JsonWalk:
    """Decodes a JSON text value by value, keeping the line of each (for file:line messages)."""

    def __init__(self, text: str, path: Path) -> None:
        self.text, self.path, self.n = text, path, len(text)
        self._dec = json.JSONDecoder()
        self._pos, self._line = 0, 1

    def skip_ws(self, p: int) -> int:
        while p < self.n and self.text[p] in " \t\r\n":
            p += 1
        return p

    def line_at(self, p: int) -> int:
        # positions are asked for in increasing order, so counting from the last one is enough
        self._line += self.text.count("\n", self._pos, p)
        self._pos = p
        return self._line

    def value(self, p: int) -> tuple[Any, int]:
        try:
            return self._dec.raw_decode(self.text, p)
        except json.JSONDecodeError as exc:
            raise SourceError(f"invalid JSON: {exc.msg}", self.path, line=self.line_at(exc.pos)) from None
        except RecursionError:
            raise SourceError("JSON nested too deeply", self.path, line=self.line_at(p)) from None

    def array(self, p: int) -> Generator[tuple[int, Any], None, int]:
        """The elements of the array whose '[' is at p; returns the position after its ']'."""
        text, n = self.text, self.n
        p = self.skip_ws(p + 1)
        if p < n and text[p] == "]":
            return p + 1
        while p < n:
            start = self.line_at(p)
            obj, end = self.value(p)
            yield start, obj
            p = self.skip_ws(end)
            if p < n and text[p] == ",":
                p = self.skip_ws(p + 1)
                continue
            if p < n and text[p] == "]":
                return p + 1
            if p < n:
                raise SourceError("expected ',' or ']' between scenes", self.path, line=self.line_at(p))
        raise SourceError("the JSON array is not closed (truncated file?)", self.path, line=self.line_at(n))

    def container(self, p: int) -> Iterator[tuple[int, Any]]:
        """DRIV-EX's `{"<split>": [scene, ...], ...}`: the scenes of every key, in file order."""
        text, n = self.text, self.n
        p = self.skip_ws(p + 1)
        while True:
            m = _KEY.match(text, p)
            if not m or not text.startswith("[", m.end()):
                raise SourceError(
                    'expected "<split>": [scenes] in the scenes object (DRIV-EX\'s layout)',
                    self.path,
                    line=self.line_at(p),
                )
            p = yield from self.array(m.end())
            p = self.skip_ws(p)
            if p < n and text[p] == ",":
                p = self.skip_ws(p + 1)
                continue
            if p < n and text[p] == "}":
                break
            raise SourceError(
                "expected ',' or '}' after a list of scenes", self.path, line=self.line_at(min(p, n))
            )
        if self.skip_ws(p + 1) != n:
            raise SourceError("text after the closing '}'", self.path, line=self.line_at(self.skip_ws(p + 1)))


def _record(obj: Any) -> tuple[str, int | None]:
    """(chat text, scene id) of one released scene: LC-LLM's {"text"}, DRIV-EX's {"data_id", "scenario",
    "goal_label"} (goal_label is DRIV-EX's counterfactual target, not the truth, so it is not read), or a
    bare string."""
    if isinstance(obj, dict) and isinstance(obj.get("scenario"), str):
        sid = obj.get("data_id")
        if sid is not None and (isinstance(sid, bool) or not isinstance(sid, int) or not 0 <= sid < 2**53):
            raise SceneError(f"data_id must be a non-negative integer, got {str(sid)[:40]!r}")
        return obj["scenario"], sid
    if isinstance(obj, dict) and isinstance(obj.get("text"), str):
        return obj["text"], None
    if isinstance(obj, str):
        return obj, None
    keys = ", ".join(sorted(obj)[:10]) if isinstance(obj, dict) else type(obj).__name__
    raise SceneError(
        "expected an object with a 'text' string (LC-LLM's released format) or with 'data_id' and "
        f"'scenario' (DRIV-EX's), got {keys}"
    )


def read_scenes(path: Path, recording_id: str, skip_bad: bool = False) -> tuple[ImportedScenes, list[str]]:
    """Parse every scene of `path`. Returns (scenes, errors): with skip_bad a malformed scene is reported
    in `errors` (file:line: what) and left out; without, the first one raises SourceError."""
    rows, lines, errors = [], [], []
    defects: Counter = Counter()
    ids: dict[int, int] = {}
    for k, (line, obj) in enumerate(iter_json_objects(path)):
        try:
            text, sid = _record(obj)
            if sid is not None and sid in ids:
                raise SceneError(f"data_id {sid} is also the id of the scene at line {ids[sid]}")
            row = parse_record(text)
        except SceneError as exc:
            if not skip_bad:
                raise SourceError(f"scene {k}: {exc}", path, line=line) from None
            errors.append(f"{path}:{line}: scene {k}: {exc}")
            continue
        if row.get("ay") is None:
            defects["ay_equals_minus_ax"] += 1
        agent = k if sid is None else sid
        ids[agent] = line
        row.update(
            sample_id=f"{recording_id}_{agent}_0",
            recording_id=recording_id,
            agent_id=agent,
            t_ins=0.0,
            kind="lane_change" if row["intention"] > 0 else "keep",
        )
        rows.append(row)
        lines.append(line)
    return ImportedScenes(rows, defects, lines), errors


def scenes_table(rows: list[dict[str, Any]]) -> pa.Table:
    """The rows as a samples table (schema types; every scene column present, unknown ones null)."""
    names = [f["name"] for f in schema.fields("samples")]
    scene_cols = [
        n for n in names if n not in ("split", "prompt", "thought") and not n.startswith(("sam_", "answer_"))
    ]
    sch = schema.arrow_schema("samples", scene_cols)
    relaxed = pa.schema([f.with_nullable(True) for f in sch])
    data = {name: [r.get(name) for r in rows] for name in scene_cols}
    for slot in SLOTS:  # empty slots: no class either
        for fld in ("id", "class", "vx", "dx", "dy", "gap", "dist"):
            data.setdefault(slot_column(slot, fld), [None] * len(rows))
    return pa.Table.from_pydict(data, schema=relaxed)
