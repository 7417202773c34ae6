"""`TrackIndex`: per-agent, frame-sorted views of a recording's tracks, interpolation at arbitrary times,
and the road-aligned target frame.

The target frame of a sample: origin at the target's position at the reference time, x along the
carriageway's direction of travel at that position (the lane markings' tangent, oriented by the lanes'
travel_direction), +y to the driver's left. The road direction, not the instantaneous heading, is used so
that y measures displacement across the lanes (a heading a few degrees off during a lane change would
otherwise bend the lateral curve by metres over 4 s).
"""

from __future__ import annotations

import numpy as np

from samllm.lanes import LaneGeometry as _LaneGeometry
from samllm.recording import Recording

_TOL = 1e-6  # frames: a time this close to a frame counts as that frame (no read of the next one)
COLUMNS = ("x", "y", "vx", "vy", "ax", "ay", "length", "width")


class TrackIndex:
    """Tracks of one recording sorted by (agent, frame), with O(log n) row lookup by (agent, frame)."""

    def __init__(self, rec: Recording):
        tr = rec.tracks
        self.rec = rec
        self.fps = rec.frame_rate
        self.first_frame = int(rec.meta["first_frame"])
        agent = tr.column("agent_id").to_numpy()
        frame = tr.column("frame").to_numpy().astype(np.int64)
        order = np.lexsort((frame, agent))
        self.agent = agent[order]
        self.frame = frame[order]
        self.cols = {c: tr.column(c).to_numpy()[order].astype(np.float64) for c in COLUMNS}
        lane = tr.column("lane_id").fill_null(0).to_numpy().astype(np.int64)
        self.lane = lane[order]
        ag = rec.agents
        self.agent_ids = ag.column("agent_id").to_numpy()
        self.agent_dir = ag.column("driving_direction").to_numpy().astype(np.int64)
        self.agent_class = np.asarray(ag.column("class").to_pylist(), dtype=object)
        self.agent_length = ag.column("length").to_numpy()
        self.agent_width = ag.column("width").to_numpy()
        # Keys agent-major then frame: key = dense agent index * span + (frame - frame_lo). A frame outside
        # [frame_lo, frame_lo + span) would land in a neighbouring agent's key range (a history before a
        # track's first frame read the previous vehicle's last frames), so `rows` checks agent and frame.
        self._frame_lo = int(self.frame.min()) if len(self.frame) else 0
        self._span = int(self.frame.max() - self._frame_lo + 1) if len(self.frame) else 1
        self.dense = np.searchsorted(self.agent_ids, self.agent)
        self.keys = self.dense * self._span + (self.frame - self._frame_lo)
        # Rows of each frame in the frame-sorted original table (for neighbour lookups).
        self.tracks_frame = frame
        self.tracks_order = np.argsort(frame, kind="stable")
        self.orig = {c: tr.column(c).to_numpy() for c in ("agent_id", "x", "y", "vx", "vy", "length")}
        self.orig["lane"] = tr.column("lane_id").fill_null(0).to_numpy().astype(np.int64)
        self.lanes = _LaneGeometry(rec.lanes)

    def agent_pos(self, agent_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(dense index into the agents table, known) for each id."""
        agent_ids = np.asarray(agent_ids)
        pos = np.clip(np.searchsorted(self.agent_ids, agent_ids), 0, max(len(self.agent_ids) - 1, 0))
        known = (self.agent_ids[pos] == agent_ids) if len(self.agent_ids) else np.zeros(len(agent_ids), bool)
        return pos, known

    def rows(self, apos: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row index in the agent-sorted arrays, found) for agent positions and integer frames."""
        apos = np.asarray(apos, dtype=np.int64)
        frames = np.asarray(frames, dtype=np.int64)
        if not len(self.keys):
            return np.zeros(np.shape(frames), dtype=np.int64), np.zeros(np.shape(frames), dtype=bool)
        key = apos * self._span + (frames - self._frame_lo)
        idx = np.clip(np.searchsorted(self.keys, key), 0, len(self.keys) - 1)
        return idx, (self.dense[idx] == apos) & (self.frame[idx] == frames)

    def frame_of(self, t: np.ndarray) -> np.ndarray:
        """Fractional frame number of times t (s)."""
        fr = np.asarray(t, dtype=np.float64) * self.fps + self.first_frame
        near = np.round(fr)
        return np.where(np.abs(fr - near) < _TOL, near, fr)

    def time_of(self, frame: np.ndarray) -> np.ndarray:
        return (np.asarray(frame, dtype=np.float64) - self.first_frame) / self.fps

    def interpolate(
        self, apos: np.ndarray, t: np.ndarray, names=COLUMNS
    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Track values of agents `apos` at times `t` (same shape, any), linear between frames.

        A time on a frame reads that frame only, so a query at or before a frame never reads a later row.

        Returns:
            (name -> values, found) where found is False when a needed row is missing.
        """
        fr = self.frame_of(t)
        f0 = np.floor(fr).astype(np.int64)
        alpha = fr - f0
        apos_b = np.broadcast_to(apos, fr.shape)
        r0, ok0 = self.rows(apos_b, f0)
        need1 = alpha > 0
        r1, ok1 = self.rows(apos_b, f0 + 1)
        found = ok0 & (ok1 | ~need1)
        r1 = np.where(need1 & ok1, r1, r0)
        out = {n: (1 - alpha) * self.cols[n][r0] + alpha * self.cols[n][r1] for n in names}
        return out, found


def to_target_frame(x, y, ox, oy, yaw) -> tuple[np.ndarray, np.ndarray]:
    """Map-frame points (m) into target frames with origin (ox, oy) and x axis at angle yaw (rad).

    All arguments broadcast; per-sample origin/yaw are usually given as [n, 1] against [n, m] points.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = x - ox, y - oy
    return c * dx + s * dy, -s * dx + c * dy


def rotate_to_target(vx, vy, yaw) -> tuple[np.ndarray, np.ndarray]:
    """Map-frame vectors (velocity m/s, acceleration m/s²) expressed in the target frame."""
    c, s = np.cos(yaw), np.sin(yaw)
    return c * vx + s * vy, -s * vx + c * vy
