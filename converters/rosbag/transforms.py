"""Moving object states from their frame into a fixed frame (map, odom, world, ...).

Every source of transforms is an edge parent -> child with time-stamped samples (the pose of the child in
the parent): /tf and /tf_static (tf2_msgs/TFMessage) and nav_msgs/Odometry (header.frame_id ->
child_frame_id, the ego pose). Where both give the same child frame, the odometry wins: it is the ego
state estimate itself, usually at a higher rate than /tf. A frame is resolved by walking up its parents to
the root; the topmost fixed frame on the way is the target (so base_link -> odom -> map ends in map).
Samples are interpolated to each stamp: linear in translation, normalised linear in the quaternion
(hemisphere-aligned), which at tf rates differs from slerp by far less than the poses' own noise. A
stamp outside an edge's samples by more than `tolerance_s` has no transform.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_FIXED_FRAMES = ("map", "world", "odom", "earth", "utm")


@dataclass
class Edge:
    parent: str
    child: str
    t_ns: np.ndarray
    trans: np.ndarray  # (n, 3)
    quat: np.ndarray  # (n, 4) x y z w
    static: bool
    source: str  # "/tf", "/tf_static" or the odometry topic


class FrameGraph:
    """The transform tree of a bag."""

    def __init__(self, fixed_frames: tuple[str, ...] = DEFAULT_FIXED_FRAMES, tolerance_s: float = 0.2):
        self.fixed = set(fixed_frames)
        self.tolerance_ns = int(tolerance_s * 1e9)
        self.edges: dict[str, Edge] = {}
        self._parts: dict[tuple[str, str, str], list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
        self._static: set[tuple[str, str, str]] = set()
        self._odometry: set[str] = set()

    def add(
        self,
        parent: list[str],
        child: list[str],
        t_ns: np.ndarray,
        trans: np.ndarray,
        quat: np.ndarray,
        source: str,
        static: bool = False,
        odometry: bool = False,
    ) -> None:
        """Add transform samples (one per entry; entries may belong to different edges).

        Args:
            parent, child: frame names per sample.
            t_ns: stamps (ns); trans (n, 3) m; quat (n, 4) x y z w: pose of the child in the parent.
            source: topic the samples come from (named in messages).
            static: samples from /tf_static (valid at every time).
            odometry: samples from nav_msgs/Odometry (preferred over /tf for the same child frame).
        """
        if odometry:
            self._odometry.add(source)
        if not len(t_ns):
            return
        pairs = np.array([f"{p}\0{c}" for p, c in zip(parent, child, strict=True)])
        for pc in np.unique(pairs):
            sel = pairs == pc
            p, c = str(pc).split("\0")
            self._parts.setdefault((p, c, source), []).append((t_ns[sel], trans[sel], quat[sel]))
            if static:
                self._static.add((p, c, source))

    def finish(self) -> None:
        """Merge the added samples into one edge per child frame (odometry over /tf)."""
        for (p, c, source), parts in sorted(self._parts.items(), key=lambda kv: kv[0][2] in self._odometry):
            t = np.concatenate([x[0] for x in parts])
            order = np.argsort(t, kind="stable")
            t, tr, q = (
                t[order],
                np.concatenate([x[1] for x in parts])[order],
                np.concatenate([x[2] for x in parts])[order],
            )
            keep = np.r_[t[1:] != t[:-1], True]  # the last sample of equal stamps wins
            q = _normalise(q[keep])
            # Later entries (odometry, sorted after /tf) replace a /tf edge to the same child.
            self.edges[c] = Edge(p, c, t[keep], tr[keep], q, (p, c, source) in self._static, source)
        self._parts.clear()

    def chain(self, frame: str) -> tuple[list[Edge], str] | tuple[None, str]:
        """The edges from `frame` up to its topmost fixed ancestor, and that frame's name.

        Returns (None, root) when no fixed frame is reached; root is where the walk ended.
        """
        edges: list[Edge] = []
        target = frame if frame in self.fixed else None
        cut = 0
        cur, seen = frame, {frame}
        while cur in self.edges:
            e = self.edges[cur]
            edges.append(e)
            cur = e.parent
            if cur in seen:
                break
            seen.add(cur)
            if cur in self.fixed:
                target, cut = cur, len(edges)
        if target is None:
            return None, cur
        return edges[:cut], target

    def to_fixed(self, edges: list[Edge], t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rotation (quaternion) and translation of the chain at each stamp, and which stamps are covered.

        Returns:
            quat (n, 4), trans (n, 3) of the frame in the fixed frame; valid (n,) bool.
        """
        n = len(t_ns)
        q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        tr = np.zeros((n, 3))
        valid = np.ones(n, bool)
        for e in edges:
            eq, et, ok = self._sample(e, t_ns)
            # T_parent_frame = T_parent_child o T_child_frame
            tr = rotate(eq, tr) + et
            q = qmul(eq, q)
            valid &= ok
        return q, tr, valid

    def _sample(self, e: Edge, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if e.static or len(e.t_ns) == 1:
            ok = np.ones(len(t), bool) if e.static else np.abs(t - e.t_ns[0]) <= self.tolerance_ns
            return np.tile(e.quat[-1], (len(t), 1)), np.tile(e.trans[-1], (len(t), 1)), ok
        ok = (t >= e.t_ns[0] - self.tolerance_ns) & (t <= e.t_ns[-1] + self.tolerance_ns)
        i = np.clip(np.searchsorted(e.t_ns, t, side="right") - 1, 0, len(e.t_ns) - 2)
        t0, t1 = e.t_ns[i], e.t_ns[i + 1]
        w = np.clip((t - t0) / np.maximum(t1 - t0, 1), 0.0, 1.0)[:, None]
        # A gap between samples longer than the tolerance is not bridged.
        gap = (t1 - t0) > 2 * self.tolerance_ns
        near = np.minimum(np.abs(t - t0), np.abs(t - t1)) <= self.tolerance_ns
        ok &= ~gap | near
        trans = e.trans[i] + w * (e.trans[i + 1] - e.trans[i])
        qa, qb = e.quat[i], e.quat[i + 1]
        qb = np.where((np.sum(qa * qb, axis=1) < 0)[:, None], -qb, qb)
        return _normalise(qa + w * (qb - qa)), trans, ok


def _normalise(q: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(q, axis=1, keepdims=True)
    return np.where(n > 0, q / np.where(n > 0, n, 1), np.array([0.0, 0.0, 0.0, 1.0]))


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (n, 4) x y z w quaternions."""
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=1,
    )


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate (n, 3) vectors by (n, 4) unit quaternions."""
    u, w = q[:, :3], q[:, 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def yaw(q: np.ndarray) -> np.ndarray:
    """Yaw (rad, about z, counter-clockwise from x) of (n, 4) quaternions."""
    x, y, z, w = q.T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def from_yaw(psi: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions of rotations by `psi` (rad) about z."""
    return np.stack([np.zeros_like(psi), np.zeros_like(psi), np.sin(psi / 2), np.cos(psi / 2)], axis=1)
