"""Summaries of recordings (`samllm info`): agents by class, frames, duration, lanes, lane changes and
channels."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from samllm.recording import Recording


def summarize(rec: Recording) -> dict[str, Any]:
    """Numbers describing one recording (counts, seconds, metres)."""
    classes = Counter(rec.agents.column("class").to_pylist())
    lanes = rec.lanes.to_pylist()
    per_cw: dict[int, list[float]] = {}
    for lane in lanes:
        per_cw.setdefault(lane["carriageway"], []).append(lane["width"])
    changes = rec.agents.column("num_lane_changes").to_numpy()
    frames = rec.tracks.column("frame").to_numpy()
    return {
        "recording_id": rec.recording_id,
        "source": rec.meta["source"],
        "frame_rate_hz": rec.frame_rate,
        "frames": int(rec.meta["num_frames"]),
        "frames_with_data": int(len(np.unique(frames))),
        "duration_s": float(rec.meta["duration"]),
        "rows": rec.tracks.num_rows,
        "agents": rec.agents.num_rows,
        "agents_by_class": dict(sorted(classes.items())),
        "carriageways": {
            cw: {"lanes": len(w), "mean_lane_width_m": round(float(np.mean(w)), 3)}
            for cw, w in sorted(per_cw.items())
        },
        "lanes_inferred": bool(rec.meta.get("lanes_inferred", False)),
        "lane_changes": int(changes.sum()),
        "agents_with_lane_change": int((changes > 0).sum()),
        "schema_version": rec.meta["schema_version"],
    }


def mcap_channels(path: Path) -> list[dict[str, Any]]:
    """Topic, schema, encoding and message count of each channel of an MCAP file (from its summary)."""
    from samllm.converters.detect import mcap_problem
    from samllm.errors import SourceError
    from samllm.store.mcap_reader import open_reader

    try:
        with open(path, "rb") as fh:
            summary = open_reader(fh).get_summary()
    except Exception:  # damaged files raise many mcap exception types
        raise SourceError(f"not a readable MCAP file ({mcap_problem(path)})", path) from None
    if summary is None:
        return []
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    out = []
    for cid, ch in sorted(summary.channels.items()):
        sch = summary.schemas.get(ch.schema_id)
        out.append(
            {
                "topic": ch.topic,
                "schema": sch.name if sch else "",
                "encoding": ch.message_encoding,
                "messages": int(counts.get(cid, 0)),
            }
        )
    return out


def format_summary(s: dict[str, Any], channels: list[dict[str, Any]] | None = None) -> str:
    """Human-readable text of `summarize` (and MCAP channels)."""
    lines = [
        f"recording {s['recording_id']} ({s['source']}, schema v{s['schema_version']})",
        f"  frames      {s['frames']} at {s['frame_rate_hz']:g} Hz, {s['duration_s']:.2f} s "
        f"({s['rows']} agent-frames)",
        f"  agents      {s['agents']}: " + ", ".join(f"{n} {c}" for c, n in s["agents_by_class"].items()),
        "  lanes       "
        + "; ".join(
            f"carriageway {cw}: {v['lanes']} lanes, {v['mean_lane_width_m']:.2f} m"
            for cw, v in s["carriageways"].items()
        )
        + (" (inferred)" if s["lanes_inferred"] else ""),
        f"  lane changes {s['lane_changes']} by {s['agents_with_lane_change']} agents",
    ]
    if channels:
        lines.append("  channels")
        width = max(len(c["topic"]) for c in channels)
        for c in channels:
            lines.append(
                f"    {c['topic']:<{width}}  {c['messages']:>7} msgs  {c['schema']} ({c['encoding']})"
            )
    return "\n".join(lines)
