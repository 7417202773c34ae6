"""Helpers of the engine tests and bench/scale.py: the content of outputs with timing fields left out, and
a task function that kills its own worker once (fault injection)."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path
from typing import Any

#: Fields that hold wall-clock measurements (they differ between any two runs, engine or not).
TIMING_KEYS = frozenset(
    {
        "latency_s",
        "latency_ms",
        "predict_s",
        "total_s",
        "s_per_prediction",
        "mean_latency_s",
        "time_per_sample_s",
        "latency_mean_s",
        "latency_p50_s",
        "latency_p90_s",
        "latency_max_s",
        "elapsed_s",
    }
)


def _strip(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k not in TIMING_KEYS}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def _decoded(data: bytes) -> Any:
    try:
        return _strip(json.loads(data))
    except (ValueError, UnicodeDecodeError):
        return data


def mcap_content(path: Path) -> dict[str, Any]:
    """Everything in an MCAP (schemas, channels, metadata, every message with its times), JSON payloads
    decoded with TIMING_KEYS removed; two runs of the same work give equal dicts."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        reader = make_reader(fh)
        meta = []
        for m in reader.iter_metadata():
            meta.append((m.name, {k: _decoded(v.encode()) for k, v in m.metadata.items()}))
        msgs = [
            (
                ch.topic,
                sch.name if sch else None,
                msg.log_time,
                msg.publish_time,
                msg.sequence,
                _decoded(msg.data),
            )
            for sch, ch, msg in reader.iter_messages(log_time_order=False)
        ]
    return {"metadata": meta, "messages": msgs}


def mcap_digest(path: Path) -> str:
    """sha256 over what mcap_content holds, streamed (bounded memory for highD-sized replays): samllm's own
    channels and metadata decoded with TIMING_KEYS removed, copied input channels as raw bytes."""
    import hashlib

    from mcap.reader import make_reader

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for m in reader.iter_metadata():
            h.update(
                json.dumps(
                    [m.name, {k: _decoded(v.encode()) for k, v in m.metadata.items()}], sort_keys=True
                ).encode()
            )
        for sch, ch, msg in reader.iter_messages(log_time_order=False):
            head = [ch.topic, sch.name if sch else None, msg.log_time, msg.publish_time, msg.sequence]
            h.update(json.dumps(head).encode())
            h.update(
                json.dumps(_decoded(msg.data), sort_keys=True).encode()
                if ch.topic.startswith("/samllm/")
                else msg.data
            )
    return h.hexdigest()


def tree_bytes(root: Path) -> dict[str, bytes]:
    """relative path -> bytes of every file under `root` (byte-identical outputs compare equal)."""
    root = Path(root)
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def tree_digest(root: Path) -> dict[str, str]:
    """relative path -> sha256 of every file under `root` (tree_bytes without holding the bytes)."""
    import hashlib

    root = Path(root)
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h = hashlib.sha256()
            with open(p, "rb") as fh:
                for block in iter(lambda fh=fh: fh.read(1 << 20), b""):
                    h.update(block)
            out[str(p.relative_to(root))] = h.hexdigest()
    return out


def kill_once(marker: str, fn, *args):
    """Run `fn(*args)`, except in the first worker that gets here: it creates `marker` and SIGKILLs its own
    process (a worker killed mid-run; Ray reruns the task elsewhere)."""
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return fn(*args)
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    os.kill(os.getpid(), signal.SIGKILL)
    raise AssertionError("unreachable")


def kill_once_stateful(state, marker: str, fn, *args):
    """kill_once for a task that gets the worker's state (a predictor) first."""
    return kill_once(marker, fn, state, *args)


def slow(seconds: float, fn, *args):
    """`fn(*args)` after `seconds` of sleep (keeps tasks in flight while a test removes a node)."""
    import time

    time.sleep(seconds)
    return fn(*args)
