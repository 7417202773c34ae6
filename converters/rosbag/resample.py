"""Resampling object states onto a fixed-rate frame grid, track by track, splitting tracks at gaps.

Frame k is the time t0 + k / rate. A track (all states of one source id) is cut where two consecutive
states are more than `max_gap_s` apart; each piece (segment) becomes one agent. A segment covers the
frames between its first and last state (a state within 10 % of a frame period of a frame counts as on
it); values are interpolated linearly between the two states around each frame, angles along the
shorter way round, and "nearest" columns (class) take the closer state's value. Vectorised over all
tracks at once (no per-track Python loop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SNAP = 0.1  # fraction of a frame period within which a state counts as on a frame


@dataclass
class Resampled:
    """Output rows (one per segment per frame) and the segments.

    Attributes:
        seg: segment index of each row; frame: frame index of each row (0 = t0).
        values: column -> resampled values per row.
        seg_key: source key of each segment; seg_first_ns: stamp of each segment's first state.
        duplicates: states dropped because their track had another state with the same stamp.
    """

    seg: np.ndarray
    frame: np.ndarray
    values: dict[str, np.ndarray]
    seg_key: np.ndarray
    seg_first_ns: np.ndarray
    duplicates: int


def resample(
    key: np.ndarray,
    t_ns: np.ndarray,
    values: dict[str, np.ndarray],
    rate: float,
    max_gap_s: float,
    t0_ns: int,
    angles: tuple[str, ...] = (),
    nearest: tuple[str, ...] = (),
) -> Resampled:
    """Resample states (any order) onto the frame grid.

    Args:
        key: source id of each state (int); t_ns: stamps (ns).
        values: float columns to interpolate (1-D, one entry per state).
        rate: frames per second; max_gap_s: longest gap (s) bridged inside one segment.
        t0_ns: stamp of frame 0.
        angles: columns interpolated as angles (rad); nearest: columns taken from the nearer state.
    """
    order = np.lexsort((t_ns, key))
    key, t_ns = key[order], t_ns[order]
    vals = {k: v[order] for k, v in values.items()}
    # Equal stamps within a track: keep the later one (the later message).
    dup = np.r_[(key[1:] == key[:-1]) & (t_ns[1:] == t_ns[:-1]), False]
    if dup.any():
        key, t_ns = key[~dup], t_ns[~dup]
        vals = {k: v[~dup] for k, v in vals.items()}
    n = len(key)
    if n == 0:
        empty = np.zeros(0, np.int64)
        return Resampled(empty, empty, {k: np.zeros(0) for k in vals}, empty, empty, int(dup.sum()))
    t = (t_ns - t0_ns) / 1e9
    seg_of, starts, ends, seg, frame = _frame_grid(key, t_ns, t, rate, int(max_gap_s * 1e9))
    out = _interpolate(vals, t, seg_of, starts, ends, seg, frame / rate, angles, nearest)
    return Resampled(seg, frame, out, key[starts], t_ns[starts], int(dup.sum()))


def _frame_grid(
    key: np.ndarray, t_ns: np.ndarray, t: np.ndarray, rate: float, gap_ns: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Segments (a source's states without a gap over `gap_ns`) and the frames each spans: (segment of
    each state, first and last state of each segment, segment and frame number of each output row)."""
    n = len(key)
    new = np.r_[True, (key[1:] != key[:-1]) | ((t_ns[1:] - t_ns[:-1]) > gap_ns)]
    seg_of = np.cumsum(new) - 1
    starts = np.flatnonzero(new)
    ends = np.r_[starts[1:], n] - 1  # index of each segment's last state
    k0 = np.ceil(t[starts] * rate - SNAP).astype(np.int64)
    k1 = np.floor(t[ends] * rate + SNAP).astype(np.int64)
    nk = np.maximum(k1 - k0 + 1, 0)
    rows = int(nk.sum())
    seg = np.repeat(np.arange(len(starts)), nk)
    frame = np.repeat(k0, nk) + (np.arange(rows) - np.repeat(np.cumsum(nk) - nk, nk))
    return seg_of, starts, ends, seg, frame


def _interpolate(
    vals: dict[str, np.ndarray],
    t: np.ndarray,
    seg_of: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    seg: np.ndarray,
    tq: np.ndarray,
    angles: tuple[str, ...],
    nearest: tuple[str, ...],
) -> dict[str, np.ndarray]:
    """Every column at times `tq` (s) within segment `seg`: linear, angles along the shorter arc, or
    the nearer state's value."""
    # Locate each frame between two states of its segment: search a key that orders by segment, then time.
    span = float(t.max() - min(t.min(), 0.0)) + 10.0
    comp = seg_of * span + t
    i = np.searchsorted(comp, seg * span + tq, side="right") - 1
    lo, hi = starts[seg], ends[seg]
    i = np.clip(i, lo, np.maximum(hi - 1, lo))
    j = np.minimum(i + 1, hi)
    dt = t[j] - t[i]
    w = np.where(dt > 0, np.clip((tq - t[i]) / np.where(dt > 0, dt, 1.0), 0.0, 1.0), 0.0)
    out: dict[str, np.ndarray] = {}
    for name, v in vals.items():
        if name in nearest:
            out[name] = np.where(w < 0.5, v[i], v[j])
        elif name in angles:
            d = np.angle(np.exp(1j * (v[j] - v[i])))
            out[name] = np.angle(np.exp(1j * (v[i] + w * d)))
        else:
            out[name] = v[i] + w * (v[j] - v[i])
    return out


def track_derivative(values: np.ndarray, agent: np.ndarray, rate: float, window_s: float = 0.2) -> np.ndarray:
    """d(values)/dt per agent on the frame grid, smoothed: a local least-squares slope.

    The slope at each row is fitted through that row's value over the rows within `window_s` either side
    (fewer at a track's ends), which keeps centimetre rounding of positions from turning into 0.25 m/s of
    velocity noise at 25 Hz. Rows must be sorted by agent then frame, one row per frame; a one-row agent
    gets 0.

    Args:
        values: one value per row; agent: agent of each row; rate: frames per second (Hz).
    """
    n = len(values)
    h = max(1, int(round(window_s * rate)))
    num = np.zeros(n)
    den = np.zeros(n)
    for k in range(1, h + 1):
        if k >= n:
            break
        same = agent[k:] == agent[:-k]
        d = np.where(same, values[k:] - values[:-k], 0.0)
        # Row i gains (x[i+k] - x[i]) * k from its k-th successor and the same from its k-th predecessor.
        num[:-k] += d * k
        num[k:] += d * k
        den[:-k] += same * k * k
        den[k:] += same * k * k
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0) * rate
