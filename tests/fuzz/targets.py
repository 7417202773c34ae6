"""Fuzz targets: a valid seed input per reader, the mutations Hypothesis draws, and the reader run on the
result. The property of every target: the reader returns, or raises a SamllmError (the CLI's exit-2 message
that names the file); any other exception is a finding.

Mutations are structured where a format has structure (a CSV cell, a JSON value, a number in LC-LLM's text,
a Parquet cell), because random bytes stop at the first parse error; raw byte edits cover the binary format
(MCAP) and the rest. `HOSTILE` holds the values that found bugs before (issue 24's campaign) and their
kind: overflowing and non-finite numbers, huge integers, non-UTF-8 bytes, empty and separator-only cells.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from hypothesis import strategies as st

#: Cell and number texts that broke readers before, and their relatives.
HOSTILE = [
    "",
    " ",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "Infinity",
    "1e400",
    "-1e400",
    "1" + "0" * 400,
    "1e-300",
    "0",
    "-0",
    "-1",
    "-5000",
    "0.5",
    "60.5",
    "2147483647",
    "2147483648",
    "9223372036854775807",
    "9223372036854775808",
    "-9223372036854775809",
    "1" + "0" * 30,
    "a",
    "1;2",
    "1e308;1.7e308",
    '"',
    '"x"',
    ",",
    "\\n",
    "1\udcff2",  # a lone surrogate: written as the byte 0xff (surrogateescape)
]

#: JSON values that broke readers before.
HOSTILE_JSON: list = [
    None,
    True,
    "a",
    "",
    -1,
    0,
    2**31,
    2**63,
    2**70,
    10**30,
    -(2**63) - 1,
    1e308,
    -1e308,
    0.5,
    1e-300,
    [],
    {},
    [1, 2],
    {"a": 1},
    "\udcff",
]


def text_cell() -> st.SearchStrategy[str]:
    return st.one_of(st.sampled_from(HOSTILE), st.text(max_size=12))


def json_value() -> st.SearchStrategy:
    leaf = st.one_of(
        st.sampled_from(HOSTILE_JSON),
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(),
        st.text(max_size=8),
    )
    return st.recursive(
        leaf,
        lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=4), kids, max_size=3),
        max_leaves=6,
    )


def encode_cell(text: str) -> bytes:
    return text.encode("utf-8", "surrogateescape")


# --- CSV (highD tracks / tracksMeta / recordingMeta) ---


@st.composite
def csv_edit(draw, n_lines: int, n_fields: int):
    """One edit of a CSV: a cell replaced, a line dropped, duplicated or cut, the file cut, bytes spliced."""
    kind = draw(st.sampled_from(["cell", "cell", "cell", "drop", "dup", "cut_line", "truncate", "bytes"]))
    line = draw(st.integers(0, n_lines - 1))
    if kind == "cell":
        return ("cell", line, draw(st.integers(0, n_fields - 1)), draw(text_cell()))
    if kind == "bytes":
        return ("bytes", draw(st.integers(0, 10_000)), draw(st.binary(min_size=1, max_size=6)))
    return (kind, line, draw(st.integers(0, 200)), None)


def apply_csv_edit(data: bytes, edit) -> bytes:
    kind = edit[0]
    if kind == "bytes":
        at = edit[1] % max(len(data), 1)
        return data[:at] + edit[2] + data[at + len(edit[2]) :]
    if kind == "truncate":
        return data[: edit[2] * max(1, len(data) // 200)]
    lines = data.split(b"\n")
    k = edit[1] % len(lines)
    if kind == "cell":
        cells = lines[k].split(b",")
        cells[edit[2] % len(cells)] = encode_cell(edit[3])
        lines[k] = b",".join(cells)
    elif kind == "drop":
        del lines[k]
    elif kind == "dup":
        lines.insert(k, lines[k])
    elif kind == "cut_line":
        lines[k] = lines[k][: edit[2] % (len(lines[k]) + 1)]
    return b"\n".join(lines)


def read_highd(folder: Path) -> None:
    """What `samllm info --check` and `samllm dataset` do with a raw highD recording."""
    from samllm.converters.highd_check import inspect_highd
    from samllm.samples.build import build_recording_samples
    from samllm.sources import open_recordings
    from samllm.validate import inspect_recording

    inspect_highd(folder)
    for rec in open_recordings(folder):
        inspect_recording(rec)
        build_recording_samples(rec)


# --- MCAP ---


def mcap_tracks_edit():
    """(message index, agent index or None for the frame header, field, new JSON value)."""
    fields = st.sampled_from(
        ["frame", "t", "agents", "agent_id", "x", "y", "vx", "vy", "ax", "ay", "heading", "lane_id", "length"]
    )
    return st.tuples(st.integers(0, 10), st.one_of(st.none(), st.integers(0, 3)), fields, json_value())


def rewrite_mcap(good: Path, out: Path, change) -> Path:
    """`good` rewritten message by message; `change(topic, index, obj)` returns the new JSON object."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(good, "rb") as src, open(out, "wb") as dst:
        reader = make_reader(src)
        w = Writer(dst)
        w.start()
        ids: dict = {}
        counts: dict = {}
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        for sch, ch, msg in reader.iter_messages(log_time_order=False):
            if ch.id not in ids:
                ids[ch.id] = w.register_channel(
                    ch.topic, ch.message_encoding, w.register_schema(sch.name, sch.encoding, sch.data)
                )
            k = counts[ch.topic] = counts.get(ch.topic, -1) + 1
            obj = change(ch.topic, k, json.loads(msg.data.decode("utf-8", "surrogateescape")))
            data = json.dumps(obj, separators=(",", ":"), ensure_ascii=False).encode(
                "utf-8", "surrogateescape"
            )
            w.add_message(ids[ch.id], msg.log_time, data, msg.publish_time)
        w.finish()
    return out


def edit_tracks(edit):
    msg_k, agent_k, key, value = edit

    def change(topic, k, obj):
        if topic != "/tracks" or k != msg_k:
            return obj
        agents = obj.get("agents")
        if agent_k is None or not isinstance(agents, list) or not agents:
            obj[key] = value
        elif isinstance(agents[agent_k % len(agents)], dict):
            agents[agent_k % len(agents)][key] = value
        return obj

    return change


def read_mcap_file(path: Path) -> None:
    from samllm.store import read_mcap
    from samllm.validate import inspect_recording

    inspect_recording(read_mcap(path))


# --- Parquet folder ---


def read_parquet_folder(folder: Path) -> None:
    from samllm.store import read_parquet
    from samllm.validate import inspect_recording

    inspect_recording(read_parquet(folder))


def set_json_field(path: Path, key_path: list[str], value) -> None:
    """Set a (possibly nested) field of the JSON object in `path` to `value`."""
    obj = json.loads(path.read_bytes().decode("utf-8", "surrogateescape"))
    node = obj
    for k in key_path[:-1]:
        node = node.setdefault(k, {}) if isinstance(node, dict) else node
    if isinstance(node, dict):
        node[key_path[-1]] = value
    path.write_bytes(json.dumps(obj, ensure_ascii=False).encode("utf-8", "surrogateescape"))


# --- LC-LLM text ---


@st.composite
def lcllm_edit(draw, n_records: int):
    """A number (or word) of one record's text replaced: (record, which match, replacement)."""
    return (draw(st.integers(0, n_records - 1)), draw(st.integers(0, 60)), draw(text_cell()))


def apply_lcllm_edit(records: list[str], edit) -> list[str]:
    import re

    k, which, new = edit
    out = list(records)
    tokens = list(re.finditer(r"-?\d+(?:\.\d+)?|[A-Za-z]+", out[k]))
    if tokens:
        m = tokens[which % len(tokens)]
        out[k] = out[k][: m.start()] + new + out[k][m.end() :]
    return out


def read_lcllm(path: Path) -> None:
    from converters.lcllm import read_scenes

    read_scenes(path, "90")


# --- adapter cards ---


def adapter_copy(dest: Path) -> Path:
    """A copy of the shipped default adapter (card, peft config, weights)."""
    from samllm.predictors.llm import default_adapter

    src = default_adapter(None)
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(src, dest)
    return dest


def read_adapter(folder: Path) -> None:
    from samllm.finetune.adapter import read_meta

    read_meta(folder)
