"""Hostile ROS message definitions and payloads: bounded code generation, no injection, named errors."""

from __future__ import annotations

import pytest

from samllm.converters.rosbag.walker import MAX_LINES, Walker, WalkerError

BASE = 1  # rosbags' field-description kinds
NAME, ARRAY, SEQUENCE = 2, 3, 4


def defs(**types):
    return {k: ([], v) for k, v in types.items()}


def test_nested_fixed_arrays_are_refused_not_unrolled():
    # a/Inner holds 100 strings; a/Mid 100 Inners; a/Outer 100 Mids: 10^6 unrolled strings.
    d = defs(
        **{
            "a/Inner": [("s", (ARRAY, ((BASE, ("string", 0)), 100)))],
            "a/Mid": [("i", (ARRAY, ((NAME, "a/Inner"), 100)))],
            "a/Outer": [("m", (ARRAY, ((NAME, "a/Mid"), 100))), ("x", (BASE, ("float64", 0)))],
        }
    )
    with pytest.raises(WalkerError, match=f"more than {MAX_LINES} steps"):
        Walker(d, "a/Outer", ["x"], cdr=True)


def test_a_recursive_definition_is_refused():
    d = defs(**{"a/Loop": [("x", (BASE, ("float64", 0))), ("next", (NAME, "a/Loop"))]})
    with pytest.raises(WalkerError, match="nested more than"):
        Walker(d, "a/Loop", ["x"], cdr=True)


def test_a_field_name_cannot_inject_code():
    evil = "x'); import os; os.system('touch /tmp/pwned'); ('"
    d = defs(**{"a/T": [(evil, (SEQUENCE, ((BASE, ("float64", 0)), 0))), ("x", (BASE, ("float64", 0)))]})
    with pytest.raises(WalkerError, match="is not an identifier"):
        Walker(d, "a/T", ["x"], cdr=True)


def test_a_one_byte_cdr_payload_is_a_walker_error():
    d = defs(**{"a/T": [("x", (BASE, ("float64", 0)))]})
    w = Walker(d, "a/T", ["x"], cdr=True)
    for raw in (b"\x00", b"", b"\x00\x01"):
        with pytest.raises(WalkerError, match="shorter than the 4-byte CDR header"):
            w.walk_batch([raw])
