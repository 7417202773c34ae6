"""Compiled field extractors for serialized ROS messages (ROS 2 CDR and ROS 1), vectorised over batches.

Deserializing every object of a tracked-objects topic into Python objects costs ~15 us per object, too
slow for 15-minute bags. Instead, for one message type and a set of wanted field paths, we generate
(once) a Python function that only walks the variable-length parts of a message and records the byte
offsets of the wanted fields; numpy then gathers the values of a whole batch of messages at once.

Paths are dot-separated field names; `[]` after a name descends into every element of a sequence or
array: `header.stamp.sec`, `objects[].pose.position.x`, `objects[].classification[].label`,
`objects[].shape.dimensions[]` (the elements of a primitive sequence), `objects[].object_id.uuid` (a
fixed primitive array, returned whole as an (n, size) array), `header.frame_id` (a string, returned as
integer codes into a list of distinct values).

Wire rules follow rosbags' serializers (and the ROS 2 rmw's CDR): little-endian CDR aligns each
primitive to its size, counts and string lengths to 4, relative to the payload start after the 4-byte
encapsulation header; the elements of a primitive sequence are aligned only when it is not empty. ROS 1
is packed (no alignment) and its strings carry no terminating NUL.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# rosbags' fielddefs node types (rosbags.interfaces.Nodetype): BASE=1, NAME=2, ARRAY=3, SEQUENCE=4.
BASE, NAME, ARRAY, SEQUENCE = 1, 2, 3, 4

PRIMITIVES: dict[str, tuple[int, str]] = {
    "bool": (1, "u1"),
    "byte": (1, "u1"),
    "char": (1, "u1"),
    "octet": (1, "u1"),
    "int8": (1, "i1"),
    "uint8": (1, "u1"),
    "int16": (2, "<i2"),
    "uint16": (2, "<u2"),
    "int32": (4, "<i4"),
    "uint32": (4, "<u4"),
    "int64": (8, "<i8"),
    "uint64": (8, "<u8"),
    "float32": (4, "<f4"),
    "float64": (8, "<f8"),
}


#: Generated lines per message type: real definitions need hundreds.
MAX_LINES = 200_000
MAX_DEPTH = 32
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,127}")


class WalkerError(Exception):
    """A message type cannot be walked (unknown type, missing field) or a message does not match it."""


@dataclass
class Leaf:
    """One wanted path: how its values come back."""

    path: str
    kind: str  # "prim" | "array" | "pseq" | "string"
    dtype: str = ""
    size: int = 0  # bytes per element
    count: int = 0  # elements of a fixed array
    level: int = 0  # number of enclosing sequences
    offsets: list[int] = field(default_factory=list)
    counts: list[int] = field(default_factory=list)  # pseq: elements per record
    codes: dict[bytes, int] = field(default_factory=dict)  # string values -> code


@dataclass
class Batch:
    """The result of walking a batch: values per path, element counts per sequence path."""

    values: dict[str, np.ndarray]
    counts: dict[str, np.ndarray]
    strings: dict[str, list[str]]
    num_messages: int


class Walker:
    """A compiled extractor for one message type.

    Args:
        fielddefs: type name -> (constants, fields), rosbags' format (`Typestore.fielddefs`, or the dict
            `get_types_from_msg` returns), holding `msgtype` and everything it refers to.
        msgtype: the root type, e.g. "derived_object_msgs/msg/ObjectArray".
        paths: the wanted field paths (see the module docstring).
        cdr: True for ROS 2 (CDR), False for ROS 1 serialization.

    Raises:
        WalkerError: a type is not defined or a path names no field.
    """

    def __init__(self, fielddefs: dict[str, Any], msgtype: str, paths: list[str], cdr: bool):
        self.fielddefs = fielddefs
        self.msgtype = msgtype
        self.cdr = cdr
        self.paths = list(paths)
        self._wanted = set(paths)
        self._prefixes = {p[:i] for p in paths for i in range(len(p) + 1) if i == len(p) or p[i] in ".["}
        self.leaves: dict[str, Leaf] = {}
        self.seq_paths: list[str] = []  # sequences that lead to a wanted path (their counts are kept)
        self._seq_counts: dict[str, list[int]] = {}
        self._lines: list[str] = []
        self._n = 0
        self._ka = 8  # known alignment of `pos` (relative to the payload start)
        self._d = 0  # pending constant offset: the true position is pos + _d
        self._compile()

    # ---- code generation -------------------------------------------------------------------------
    def _emit(self, line: str, indent: int) -> None:
        # Fixed arrays of messages are unrolled: nested ones multiply (a 23 KB bag once asked for 4 GB of
        # code). A definition that needs more than MAX_LINES lines is refused; its topic is skipped.
        if len(self._lines) >= MAX_LINES:
            raise WalkerError(
                f"{self.msgtype}: definition too large to decode (nested fixed arrays need more than "
                f"{MAX_LINES} steps per message)"
            )
        self._lines.append("    " * indent + line)

    def _var(self) -> str:
        self._n += 1
        return f"v{self._n}"

    def _flush(self, indent: int) -> None:
        if self._d:
            self._emit(f"pos += {self._d}", indent)
            self._d = 0

    def _align(self, a: int, indent: int) -> None:
        if not self.cdr or a <= 1:
            return
        if self._ka >= a:
            self._d = (self._d + a - 1) // a * a
            return
        self._emit(f"pos = (pos + {self._d + a - 1}) & {-a}", indent)
        self._d = 0
        self._ka = a

    def _after_runtime_advance(self, known: int) -> None:
        self._ka = known if self.cdr else 8

    def _fields(self, typename: str) -> list[tuple[str, Any]]:
        try:
            fields = list(self.fielddefs[typename][1])
        except KeyError:
            raise WalkerError(f"message type {typename!r} is not defined") from None
        # Field names come from the bag (its message definitions) and end up in generated code's strings:
        # only plain identifiers are accepted, whatever the parser let through.
        for name, _ in fields:
            if not isinstance(name, str) or not _IDENT.fullmatch(name):
                raise WalkerError(f"{typename}: field name {name!r} is not an identifier")
        return fields

    def _compile(self) -> None:
        self._emit("def walk(buf, pos, end):", 0)
        self._type(self.msgtype, "", 1, 0)
        self._emit(f"return pos + {self._d}", 1)
        missing = [p for p in self.paths if p not in self.leaves]
        if missing:
            raise WalkerError(f"{self.msgtype} has no field {missing[0]!r}")
        env: dict[str, Any] = {"U32": struct.Struct("<I").unpack_from, "WalkerError": WalkerError}
        for i, leaf in enumerate(self.leaves.values()):
            env[f"o{i}"] = leaf.offsets.append
            env[f"c{i}"] = leaf.counts.append
            env[f"s{i}"] = leaf.codes
        for i, p in enumerate(self.seq_paths):
            env[f"n{i}"] = self._seq_counts[p].append
        self.source = "\n".join(self._lines)
        exec(compile(self.source, f"<walker {self.msgtype}>", "exec"), env)  # noqa: S102 (our own code)
        self._walk = env["walk"]

    def _leaf_index(self, path: str) -> int:
        return list(self.leaves).index(path)

    def _type(self, typename: str, prefix: str, indent: int, level: int) -> None:
        if prefix.count(".") > MAX_DEPTH:  # a type that contains itself, directly or not
            raise WalkerError(
                f"{self.msgtype}: types nested more than {MAX_DEPTH} deep (a recursive definition?)"
            )
        for name, desc in self._fields(typename):
            self._field(prefix + name, desc, indent, level)

    def _wants(self, path: str) -> bool:
        return path in self._prefixes

    def _string(self, path: str, indent: int, level: int, record: bool) -> None:
        self._align(4, indent)
        v = self._var()
        self._emit(f"{v} = U32(buf, pos + {self._d})[0]", indent)
        if record:
            self.leaves.setdefault(path, Leaf(path, "string", level=level))
            i = self._leaf_index(path)
            strlen = f"{v} - 1" if self.cdr else v
            # ROS 2 lengths count the terminating NUL; an empty string still has it.
            self._emit(f"k = bytes(buf[pos + {self._d + 4}:pos + {self._d + 4} + max({strlen}, 0)])", indent)
            self._emit(f"o{i}(s{i}.setdefault(k, len(s{i})))", indent)
        self._emit(f"pos += {self._d + 4} + {v}", indent)
        self._d = 0
        self._after_runtime_advance(1)

    def _field(self, path: str, desc: Any, indent: int, level: int) -> None:
        kind, info = desc
        wanted = path in self._wanted
        if kind == BASE:
            self._base_field(path, info[0], indent, level, wanted)
        elif kind == NAME:
            if wanted:
                raise WalkerError(f"{path} is a message, not a field; name one of its fields")
            self._type(info, path + ".", indent, level)
        elif kind == ARRAY:
            self._array_field(path, info, indent, level, wanted)
        else:
            self._sequence_field(path, info[0], indent, level)

    def _base_field(self, path: str, tname: str, indent: int, level: int, wanted: bool) -> None:
        if tname == "string":
            self._string(path, indent, level, wanted)
            return
        if tname not in PRIMITIVES:
            raise WalkerError(f"{path}: unsupported primitive type {tname!r}")
        size, dtype = PRIMITIVES[tname]
        self._align(size, indent)
        if wanted:
            self.leaves[path] = Leaf(path, "prim", dtype, size, level=level)
            self._emit(f"o{self._leaf_index(path)}(pos + {self._d})", indent)
        self._d += size

    def _array_field(self, path: str, info: Any, indent: int, level: int, wanted: bool) -> None:
        """A fixed-length array: primitives as one block, strings and messages unrolled."""
        sub, n = info
        elem_path = path + "[]"
        if sub[0] == BASE and sub[1][0] != "string":
            size, dtype = PRIMITIVES[sub[1][0]]
            self._align(size, indent)
            if wanted or elem_path in self._wanted:
                key = elem_path if elem_path in self._wanted else path
                self.leaves[key] = Leaf(key, "array", dtype, size, n, level=level)
                self._emit(f"o{self._leaf_index(key)}(pos + {self._d})", indent)
            self._d += size * n
            return
        # Arrays of strings or messages: unrolled, each element walked like a field.
        for _ in range(n):
            if sub[0] == BASE:
                self._field(elem_path, sub, indent, level + 1)
            else:
                self._type(sub[1], elem_path + ".", indent, level + 1)

    def _sequence_field(self, path: str, sub: Any, indent: int, level: int) -> None:
        """A sequence: a uint32 count, then the elements."""
        elem_path = path + "[]"
        self._align(4, indent)
        v = self._var()
        self._emit(f"{v} = U32(buf, pos + {self._d})[0]", indent)
        self._emit(f"pos += {self._d + 4}", indent)
        self._d = 0
        self._ka = 4 if self.cdr else 8
        self._emit(
            f"if {v} > end - pos: raise WalkerError({path + ': sequence longer than the message'!r})", indent
        )
        if sub[0] == BASE and sub[1][0] != "string":
            size, dtype = PRIMITIVES[sub[1][0]]
            if self.cdr and size > 4:
                self._emit(f"if {v}: pos = (pos + {size - 1}) & {-size}", indent)
            if elem_path in self._wanted:
                self.leaves[elem_path] = Leaf(elem_path, "pseq", dtype, size, level=level + 1)
                i = self._leaf_index(elem_path)
                self._emit(f"o{i}(pos)", indent)
                self._emit(f"c{i}({v})", indent)
            self._emit(f"pos += {v} * {size}", indent)
            self._after_runtime_advance(min(4, size))
            return
        # Not wanted: still walk every element, since elements may hold strings or sequences.
        self._loop(v, elem_path, sub, indent, level, record=self._wants(elem_path))

    def _loop(self, v: str, elem_path: str, sub: Any, indent: int, level: int, record: bool) -> None:
        if record:
            self._seq_counts[elem_path] = []
            self.seq_paths.append(elem_path)
            self._emit(f"n{len(self.seq_paths) - 1}({v})", indent)
        fixed = self._fixed_size(sub)
        if fixed is not None and not record:
            # Fixed-size elements (no strings, no sequences) are skipped in one step. A CDR element
            # starts aligned to its first field, so the elements are contiguous only when that is also
            # its largest alignment and its size is a multiple of it.
            size, first, align = fixed
            if not self.cdr:
                self._emit(f"pos += {v} * {size}", indent)
                return
            if first == align and size % align == 0:
                if align > 4:
                    self._emit(f"if {v}: pos = (pos + {align - 1}) & {-align}", indent)
                self._emit(f"pos += {v} * {size}", indent)
                self._after_runtime_advance(min(4, align))
                return
        self._emit(f"for _ in range({v}):", indent)
        self._ka = 1 if self.cdr else 8
        self._d = 0
        if sub[0] == BASE:
            self._field(elem_path, sub, indent + 1, level + 1)
        else:
            self._type(sub[1], elem_path + ".", indent + 1, level + 1)
        self._flush(indent + 1)
        self._emit("pass", indent + 1)
        self._ka = 1 if self.cdr else 8
        self._d = 0

    def _fixed_size(self, desc: Any) -> tuple[int, int, int] | None:
        """(size, first-field alignment, largest alignment) of a type without strings and sequences,
        laid out from a start aligned to its largest alignment; None for variable-size types."""
        kind, info = desc
        if kind == BASE:
            if info[0] not in PRIMITIVES:
                return None
            s = PRIMITIVES[info[0]][0]
            return s, s, s
        if kind == ARRAY:
            inner = self._fixed_size(info[0])
            if inner is None or info[1] == 0:
                return None
            return inner[0] * info[1], inner[1], inner[2]
        if kind == SEQUENCE:
            return None
        pos, first, align = 0, 0, 1
        for _, d in self._fields(info):
            inner = self._fixed_size(d)
            if inner is None:
                return None
            s, f, a = inner
            first = first or f
            if self.cdr:
                pos = (pos + a - 1) // a * a
                align = max(align, a)
            pos += s
        return (pos, first, align) if first else None

    # ---- running ---------------------------------------------------------------------------------
    def walk_batch(self, raws: list[bytes]) -> Batch:
        """Walk serialized messages (ROS 2: with their 4-byte CDR header) and gather the wanted values.

        Raises:
            WalkerError: a message is shorter or longer than its type says (the definition does not
                match the data), or is big-endian CDR.
        """
        for leaf in self.leaves.values():
            leaf.offsets.clear()
            leaf.counts.clear()
        for p in self.seq_paths:
            self._seq_counts[p].clear()
        buf, spans = self._pack(raws)
        for k, (start, end) in enumerate(spans):
            self._walk_one(buf, k, start, end)
        return self._gather_values(buf, len(raws))

    def _pack(self, raws: list[bytes]) -> tuple[bytes, list[tuple[int, int]]]:
        """The messages in one buffer, and each payload's (start, end) in it."""
        ba = bytearray()
        spans = []
        hdr = 4 if self.cdr else 0
        for k, raw in enumerate(raws):
            if self.cdr and len(raw) < 4:
                raise WalkerError(f"message {k}: {len(raw)} byte(s), shorter than the 4-byte CDR header")
            if self.cdr:
                # Each payload starts at a multiple of 8 in the batch buffer, so CDR alignment relative
                # to the payload start is alignment of the absolute position.
                ba += b"\0" * ((-(len(ba) + 4)) % 8)
            start = len(ba) + hdr
            ba += raw
            spans.append((start, len(ba)))
        return bytes(ba), spans

    def _walk_one(self, buf: bytes, k: int, start: int, end: int) -> None:
        """Walk message `k` (payload buf[start:end]), recording the offsets of the wanted values."""
        if self.cdr:
            if buf[start - 3] != 1:
                raise WalkerError(
                    f"message {k}: not little-endian CDR (header {buf[start - 4 : start].hex()})"
                )
        try:
            stop = self._walk(buf, start, end)
        except (struct.error, IndexError) as exc:
            raise WalkerError(f"message {k}: shorter than its type {self.msgtype} ({exc})") from None
        # rmw implementations may pad a CDR payload to a multiple of 4 bytes; nothing else may be left.
        slack = end - stop
        if slack != 0 and not (self.cdr and 0 < slack < 4 and (end - start) % 4 == 0):
            raise WalkerError(
                f"message {k}: {end - start} bytes, but its type {self.msgtype} accounts for "
                f"{stop - start} (the definition does not match the data)"
            )

    def _gather_values(self, buf: bytes, n_messages: int) -> Batch:
        """The recorded offsets turned into value arrays (strings decoded, sequences expanded)."""
        u8 = np.frombuffer(buf, np.uint8)
        values: dict[str, np.ndarray] = {}
        strings: dict[str, list[str]] = {}
        counts: dict[str, np.ndarray] = {p: np.asarray(self._seq_counts[p], np.int64) for p in self.seq_paths}
        for path, leaf in self.leaves.items():
            off = np.asarray(leaf.offsets, np.int64)
            if leaf.kind == "string":
                values[path] = off
                strings[path] = [b.decode("utf-8", "replace") for b in leaf.codes]
                leaf.codes.clear()
            elif leaf.kind == "pseq":
                cnt = np.asarray(leaf.counts, np.int64)
                counts[path] = cnt
                if cnt.sum():
                    first = np.repeat(off, cnt)
                    within = np.arange(len(first)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
                    off = first + within * leaf.size
                else:
                    off = np.zeros(0, np.int64)
                values[path] = _gather(u8, off, leaf.size, leaf.dtype)
            elif leaf.kind == "array":
                block = (
                    u8[off[:, None] + np.arange(leaf.size * leaf.count)]
                    if len(off)
                    else np.zeros((0, leaf.size * leaf.count), np.uint8)
                )
                values[path] = np.ascontiguousarray(block).view(leaf.dtype).reshape(len(off), leaf.count)
            else:
                values[path] = _gather(u8, off, leaf.size, leaf.dtype)
        return Batch(values, counts, strings, n_messages)


def _gather(u8: np.ndarray, offsets: np.ndarray, size: int, dtype: str) -> np.ndarray:
    if not len(offsets):
        return np.zeros(0, dtype)
    raw = u8[offsets[:, None] + np.arange(size)]
    return np.ascontiguousarray(raw).view(dtype).reshape(len(offsets))
