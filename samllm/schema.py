"""The unified schema: loads schemas/unified.json and builds Arrow schemas and MCAP JSON schemas from it.

This is the one place that knows the schema; readers call `conform`/`validate`, writers call
`arrow_schema`, nothing else names columns on its own.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from functools import cache
from importlib import resources
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc

from samllm.errors import SchemaError

SCHEMA_NAME = "samllm-unified"

#: Per table, the callables that add fields registered at run time (add_fields).
_PROVIDERS: dict[str, list[Callable[[set[str]], list[dict[str, Any]]]]] = {}

_ARROW_TYPES: dict[str, pa.DataType] = {
    "string": pa.string(),
    "bool": pa.bool_(),
    "int8": pa.int8(),
    "int16": pa.int16(),
    "int32": pa.int32(),
    "int64": pa.int64(),
    "float32": pa.float32(),
    "float64": pa.float64(),
    "list<float64>": pa.list_(pa.float64()),
}
_JSON_TYPES = {
    "string": "string",
    "bool": "boolean",
    "int8": "integer",
    "int16": "integer",
    "int32": "integer",
    "int64": "integer",
    "float32": "number",
    "float64": "number",
}


@cache
def load() -> dict[str, Any]:
    """The parsed schemas/unified.json."""
    text = resources.files("samllm.schemas").joinpath("unified.json").read_text(encoding="utf-8")
    return json.loads(text)


def version() -> int:
    """The schema version this samllm writes."""
    return int(load()["version"])


#: Frame rates a recording may have (Hz): highD's is 25, ROS resampling 10-100; a tiny rate (1e-300) makes
#: every time overflow the MCAP clock, a huge one is no recording.
FRAME_RATE_MIN_HZ = 0.1
FRAME_RATE_MAX_HZ = 1000.0
#: Recording times (s, t = frame / frame_rate from the first frame) must fit MCAP's unsigned 64-bit ns clock,
#: with room: at most about 292 years.
MAX_TIME_S = 2**63 / 1e9


def frame_rate_problem(value: object) -> str | None:
    """Why `value` is not a usable frame rate (Hz), or None."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        return f"frame rate must be a number, got {str(value)[:40]!r}"
    if not FRAME_RATE_MIN_HZ <= v <= FRAME_RATE_MAX_HZ:
        return f"frame rate must be in [{FRAME_RATE_MIN_HZ:g}, {FRAME_RATE_MAX_HZ:g}] Hz, got {v:g}"
    return None


def check_recording_id(value: object, where: str = "") -> str:
    """`value` if it is a safe recording id (schema `recording_id_pattern`, no '..'), else SchemaError.

    Recording ids come from file contents (metadata, recording.json, a bag's name) and name output files
    and folders; an id like '../x', '/etc' or 'a/b' would place outputs outside the output folder.
    """
    import re

    ctx = f"{where}: " if where else ""
    pattern = load()["recording_id_pattern"]
    if not isinstance(value, str) or not re.fullmatch(pattern, value) or ".." in value:
        raise SchemaError(
            f"{ctx}recording_id {value!r} is not a safe id: it must match {pattern} and not contain "
            "'..' (it names output files)"
        )
    return value


def readable_versions() -> tuple[int, ...]:
    """Schema versions whose recordings this samllm reads (the recordings tables did not change)."""
    return tuple(int(v) for v in load().get("reads_versions", [version()]))


def fields(table: str, include_optional: bool = True) -> list[dict[str, Any]]:
    """Field descriptions (name, type, unit, nullable, optional, description) of one table."""
    try:
        spec = load()["tables"][table]
    except KeyError:
        raise SchemaError(f"unknown table {table!r}; tables are {', '.join(load()['tables'])}") from None
    out = [f for f in spec["fields"] if include_optional or not f.get("optional")]
    if include_optional:
        defined = {f["name"] for f in spec["fields"]}
        for provider in _PROVIDERS.get(table, ()):
            out += provider(defined)
    return out


def add_fields(table: str, provider: Callable[[set[str]], list[dict[str, Any]]]) -> None:
    """Let `provider` add optional fields to `table` beyond the schema file's: it is called with the names the
    file defines and returns field descriptions in the file's form. The answer-format registry
    (samllm.prompts.formats) adds the `answer_<name>` columns of formats registered beyond the built-in
    ones; the schema is told instead of asking it, so it imports nothing above itself."""
    if provider not in _PROVIDERS.setdefault(table, []):
        _PROVIDERS[table].append(provider)


def field_names(table: str, include_optional: bool = True) -> list[str]:
    return [f["name"] for f in fields(table, include_optional)]


def future_fields(table: str) -> frozenset[str]:
    """Names of the fields of `table` marked `"future": true`: ground truth and what is made from it (labels,
    fits, answers), which a predictor must never see."""
    return frozenset(f["name"] for f in fields(table) if f.get("future"))


def units(table: str) -> dict[str, str | None]:
    """Field name -> unit string (None for unit-less fields)."""
    return {f["name"]: f["unit"] for f in fields(table)}


def arrow_type(type_name: str) -> pa.DataType:
    return _ARROW_TYPES[type_name]


def json_type(type_name: str) -> str:
    """The JSON schema type of a scalar unified type (`int8` -> `integer`); unknown names are strings."""
    return _JSON_TYPES.get(type_name, "string")


def arrow_schema(table: str, columns: list[str] | None = None) -> pa.Schema:
    """Arrow schema of `table`, restricted to `columns` (in schema order) when given.

    Units and descriptions go into field metadata and, because some tools drop field metadata, also into
    one file-level key `samllm.units` (JSON: field -> unit).
    """
    chosen = [f for f in fields(table) if columns is None or f["name"] in columns]
    arrow_fields = [
        pa.field(
            f["name"],
            arrow_type(f["type"]),
            nullable=bool(f["nullable"]),
            metadata={"unit": f["unit"] or "", "description": f["description"]},
        )
        for f in chosen
    ]
    meta = {
        "samllm.schema": SCHEMA_NAME,
        "samllm.schema_version": str(version()),
        "samllm.table": table,
        "samllm.units": json.dumps({f["name"]: f["unit"] for f in chosen}),
    }
    return pa.schema(arrow_fields, metadata=meta)


def conform(table: str, data: pa.Table, where: str = "") -> pa.Table:
    """Cast `data` to the schema of `table`: schema column order, exact types, schema metadata.

    Required fields must be present and non-null where the schema says so; optional fields may be
    absent; a column the schema does not define is an error (nothing else invents columns).

    Raises:
        SchemaError: naming the table, the field and (with `where`) the file.
    """
    ctx = f"{where}: " if where else ""
    known = {f["name"]: f for f in fields(table)}
    extra = [c for c in data.column_names if c not in known]
    if extra:
        raise SchemaError(f"{ctx}{table}: columns not in the unified schema: {', '.join(extra)}")
    missing = [f["name"] for f in fields(table, include_optional=False) if f["name"] not in data.column_names]
    if missing:
        raise SchemaError(f"{ctx}{table}: missing required field(s): {', '.join(missing)}")
    present = [name for name in known if name in data.column_names]
    target = arrow_schema(table, present)
    arrays = []
    for fld in target:
        col = data.column(fld.name)
        if col.type != fld.type:
            try:
                col = col.cast(fld.type, safe=True)
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
                raise SchemaError(
                    f"{ctx}{table}.{fld.name}: cannot be read as {fld.type} (found {col.type}): {exc}"
                ) from None
        if not fld.nullable and col.null_count:
            first = pc.index(pc.is_null(col), True).as_py()
            raise SchemaError(f"{ctx}{table}.{fld.name}: null in a non-nullable field (first at row {first})")
        arrays.append(col)
    return pa.Table.from_arrays(arrays, schema=target)


def conform_record(table: str, record: dict[str, Any], where: str = "") -> dict[str, Any]:
    """Validate one row given as a dict (recording.json) against `table`; returns it in schema order.

    Each value is converted to its field's type on its own, so a value that does not fit (10**30 frames, a
    list for a rate) is a SchemaError naming the field, not an OverflowError from Arrow."""
    ctx = f"{where}: " if where else ""
    if not isinstance(record, dict):
        raise SchemaError(f"{ctx}{table}: expected an object of fields, got {type(record).__name__}")
    known = {f["name"]: f for f in fields(table)}
    cols = {}
    for key, value in record.items():
        f = known.get(key)
        try:
            cols[str(key)] = pa.array([value], type=arrow_type(f["type"]) if f else None)
        except (
            pa.ArrowInvalid,
            pa.ArrowTypeError,
            pa.ArrowNotImplementedError,
            OverflowError,
            TypeError,
        ) as exc:
            what = f"a {f['type']}" if f else "a value Arrow can hold"
            raise SchemaError(f"{ctx}{table}.{key}: {str(value)[:40]!r} is not {what} ({exc})") from None
    data = pa.table(cols) if cols else pa.table({})
    return conform(table, data, where).to_pylist()[0]


def json_schema_for_rows(table: str, columns: list[str], title: str, description: str) -> dict[str, Any]:
    """A JSON schema (draft 2020-12) for an object whose properties are `columns` of `table`."""
    props: dict[str, Any] = {}
    for f in fields(table):
        if f["name"] not in columns:
            continue
        jt: Any = json_type(f["type"])
        if f["nullable"]:
            jt = [jt, "null"]
        desc = f["description"] + (f" [{f['unit']}]" if f["unit"] else "")
        props[f["name"]] = {"type": jt, "description": desc}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
        "required": [c for c in columns],
    }


def markdown() -> str:
    """The human page schemas/README.md, generated from unified.json (a test keeps them equal)."""
    s = load()
    out = [
        f"# The samllm unified schema, version {s['version']}",
        "",
        "Generated from `schemas/unified.json` by `samllm schema --markdown`; edit the JSON, not this page.",
        "",
        s["description"],
        "",
        "## Frames",
        "",
    ]
    out += [f"- **{name}**: {text}" for name, text in s["frames"].items()]
    out += ["", "## Time", "", s["time"], "", "## Lanes", "", s["lanes"], ""]
    out += [
        "## Layout on disk",
        "",
        "`samllm convert INPUT OUTDIR` writes, per recording: `OUTDIR/<recording_id>/tracks.parquet`,",
        "`agents.parquet`, `lanes.parquet`, `recording.json` and `OUTDIR/<recording_id>.mcap`. Parquet "
        "files are",
        "zstd-compressed and carry the file-level metadata keys `samllm.schema`, `samllm.schema_version`,",
        "`samllm.table` and `samllm.units` (JSON: field -> unit).",
        "",
        "The MCAP file holds the channels `/tracks` (one JSON message per frame: "
        "`{timestamp, frame, t, agents: [...]}`",
        "with one object per agent holding the tracks fields), `/agents` and `/lanes` (one JSON message at "
        "t = 0",
        "with all rows), `/scene` (`foxglove.SceneUpdate` as JSON: a cube and a label per vehicle, lane "
        "markings",
        "as lines, frame `map`), and the metadata record `samllm.recording` (the recordings row, values as "
        "JSON",
        "text). Chunks are zstd-compressed with full message indexes and CRCs.",
        "",
    ]
    out += ["## Field flags", ""] + [f"- **{k}**: {v}" for k, v in s["field_flags"].items()] + [""]
    for name, spec in s["tables"].items():
        out += [f"## `{name}` ({spec['file']})", "", spec["description"], ""]
        out += _field_rows(spec["fields"])
    for name, spec in s["messages"].items():
        out += [f"## MCAP message `{name}`", "", spec["description"], ""]
        if "table" in spec:
            omitted = ", ".join(f"`{n}`" for n in spec.get("omit", ()))
            out += [
                f"Each item of `{spec['list']}` holds the fields of the `{spec['table']}` table (except "
                f"{omitted}) and these:",
                "",
            ]
        out += _field_rows(spec["fields"])
    return "\n".join(out)


def _field_rows(specs: list[dict[str, Any]]) -> list[str]:
    """A Markdown table of field specs, flags after the name."""
    out = ["| field | type | unit | nullable | description |", "|---|---|---|---|---|"]
    for f in specs:
        flags = "".join(f" ({k})" for k in ("optional", "future") if f.get(k))
        out.append(
            f"| `{f['name']}`{flags} | {f['type']} | {f['unit'] or ''} | {'yes' if f['nullable'] else 'no'} "
            f"| {f['description']} |"
        )
    return out + [""]
