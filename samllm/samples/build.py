"""All prediction samples of one recording: lane-change events, seeded keep-lane samples, SAM fits."""

from __future__ import annotations

import zlib
from collections import Counter

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from samllm import sam
from samllm.recording import Recording
from samllm.samples.config import SampleConfig
from samllm.samples.events import LaneChanges, detect_lane_changes, first_change_after
from samllm.samples.make import make_samples
from samllm.samples.tracks import TrackIndex


def keep_lane_candidates(
    index: TrackIndex, cfg: SampleConfig, events: LaneChanges | None = None
) -> np.ndarray:
    """Agent-sorted row indices whose whole window (history, gap, horizon) has contiguous frames of the
    same vehicle on one lane (no lane change, never off-lane), and no lane-change crossing of the vehicle
    within cfg.keep_margin_s of the window (`events`, detected when None)."""
    fps = index.fps
    h = int(np.ceil(cfg.history_s * fps - 1e-6))
    f = int(np.ceil((cfg.gap_s + cfg.horizon_s) * fps - 1e-6))
    a, fr, lane = index.agent, index.frame, index.lane
    n = len(a)
    if n <= h + f:
        return np.zeros(0, dtype=np.int64)
    # A "break" at row r: a different vehicle, a frame gap, a lane change or no lane, relative to r - 1.
    brk = np.ones(n, dtype=np.int64)
    brk[1:] = ((a[1:] != a[:-1]) | (fr[1:] != fr[:-1] + 1) | (lane[1:] != lane[:-1])).astype(np.int64)
    brk |= (lane == 0).astype(np.int64)
    cum = np.cumsum(brk)
    r = np.arange(h, n - f)
    # No break strictly after the window's first row up to its last row, and the first row has a lane.
    ok = (cum[r + f] - cum[r - h] == 0) & (lane[r - h] != 0)
    r = r[ok]
    events = events if events is not None else detect_lane_changes(index)
    if len(events) and cfg.keep_margin_s > 0:
        t = index.time_of(fr[r])
        lo = t - cfg.history_s - cfg.keep_margin_s
        hi = t + cfg.gap_s + cfg.horizon_s + cfg.keep_margin_s
        near = first_change_after(events, a[r], lo - 1e-6, hi + 1e-6) > 0
        r = r[~near]
    return r


def _rng(cfg: SampleConfig, recording_id: str) -> np.random.Generator:
    return np.random.default_rng([cfg.seed, zlib.crc32(recording_id.encode())])


def _overlapping(events: LaneChanges, cfg: SampleConfig) -> np.ndarray:
    """Events with another lane change of the same vehicle inside their window."""
    bad = np.zeros(len(events), dtype=bool)
    # The earliest phase's history starts max(lc_offsets) before the crossing.
    lo, hi = cfg.history_s + max(cfg.lc_offsets), cfg.gap_s + cfg.horizon_s
    order = np.lexsort((events.t_ins, events.agent_id))
    a, t = events.agent_id[order], events.t_ins[order]
    same = a[1:] == a[:-1]
    dt = t[1:] - t[:-1]
    # The later event sits in the earlier one's horizon, and the earlier one in the later one's history.
    bad_pair = same & ((dt <= hi) | (dt <= lo))
    bad[order[1:][bad_pair]] = True
    bad[order[:-1][bad_pair]] = True
    return bad


def fit_sam_columns(table: pa.Table, model: str) -> tuple[pa.Table, np.ndarray]:
    """Fit SAM `model` to the lane-change rows' ground truth; adds sam_* columns (null for keep rows).

    Returns:
        (table with sam_model, sam_W, sam_D, sam_v0, sam_dvx, sam_rmse, sam_rmse_x, sam_fit_ok, failed mask)
    """
    n = table.num_rows
    intention = table.column("intention").fill_null(0).to_numpy()
    lc = np.flatnonzero(intention > 0)
    params = np.full((n, 4), np.nan)
    rmse = np.full(n, np.nan)
    rmse_x = np.full(n, np.nan)
    ok = np.zeros(n, dtype=bool)
    if len(lc):
        sub = table.take(pa.array(lc))
        k = len(sub.column("gt_t")[0].as_py())
        gt_t = np.asarray(sub.column("gt_t")[0].as_py())
        gy = pc.list_flatten(sub.column("gt_y")).to_numpy().reshape(-1, k)
        gx = pc.list_flatten(sub.column("gt_x")).to_numpy().reshape(-1, k)
        res = sam.fit(model, gt_t, gy, gx, sub.column("vx").to_numpy())
        params[lc], rmse[lc], rmse_x[lc], ok[lc] = res.params, res.rmse, res.rmse_x, res.success
    is_lc = intention > 0
    mask = ~is_lc
    cols = {
        "sam_model": pa.array([model if m else None for m in is_lc], pa.string()),
        **{
            f"sam_{name}": pa.array(params[:, i], pa.float64(), mask=mask)
            for i, name in enumerate(sam.PARAM_NAMES)
        },
        "sam_rmse": pa.array(rmse, pa.float64(), mask=mask),
        "sam_rmse_x": pa.array(rmse_x, pa.float64(), mask=mask),
        "sam_fit_ok": pa.array(ok, pa.bool_(), mask=mask),
    }
    for name, arr in cols.items():
        table = table.append_column(name, arr)
    return table, is_lc & ~ok


def build_recording_samples(rec: Recording, cfg: SampleConfig | None = None) -> tuple[pa.Table, dict]:
    """Lane-change and keep-lane samples of one recording, SAM-fitted, with drop-reason counts.

    Returns:
        (table, stats): the table has the make_samples columns (drop_reason removed, only usable rows)
        plus the sam_* columns; stats holds counts per intention and per drop reason.
    """
    cfg = cfg or SampleConfig()
    index = TrackIndex(rec)
    events = detect_lane_changes(index)
    dropped: Counter = Counter(events.dropped)
    lc = _lane_change_samples(rec, index, events, cfg, dropped)
    keep, n_cand = _keep_samples(rec, index, events, cfg, lc.num_rows, dropped)
    table = pa.concat_tables([lc, keep]).drop_columns(["drop_reason"])
    table, failed = fit_sam_columns(table, cfg.sam_model)
    if failed.any():
        dropped["lane_change:sam_fit_failed"] += int(failed.sum())
        table = table.filter(pa.array(~failed))
    labels = table.column("intention").to_numpy()
    offsets = np.asarray(cfg.lc_offsets, dtype=np.float64)
    stats = {
        "recording_id": rec.recording_id,
        "lane_change_events": len(events),
        "keep_candidates": n_cand,
        "samples": {
            "keep": int((labels == 0).sum()),
            "left": int((labels == 1).sum()),
            "right": int((labels == 2).sum()),
        },
        "lane_change_phases": {
            f"{o:g}": int(n) for o, n in zip(offsets, _phase_counts(table, offsets), strict=True)
        },
        "dropped": dict(sorted(dropped.items())),
    }
    return table, stats


def _lane_change_samples(
    rec: Recording, index: TrackIndex, events: LaneChanges, cfg: SampleConfig, dropped: Counter
) -> pa.Table:
    """The usable samples of each lane-change event at each phase (cfg.lc_offsets s before the crossing),
    with lc_offset_s; counts the dropped ones into `dropped`."""
    keep_ev = np.ones(len(events), dtype=bool)
    if cfg.drop_overlapping and len(events):
        over = _overlapping(events, cfg)
        dropped["another_lane_change_in_window"] += int(over.sum())
        keep_ev &= ~over
    sel = np.flatnonzero(keep_ev)
    offsets = np.asarray(cfg.lc_offsets, dtype=np.float64)
    ev_sel = np.repeat(sel, len(offsets))  # each event once per phase, phases in config order
    off = np.tile(offsets, len(sel))
    lc = make_samples(
        rec,
        events.agent_id[ev_sel],
        events.t_ins[ev_sel] - off,
        True,
        cfg,
        intention=events.intention[ev_sel],
        kind="lane_change",
        index=index,
        events=events,
    )
    lc = lc.append_column("lc_offset_s", pa.array(off, pa.float64()))
    reasons = lc.column("drop_reason")
    dropped.update(f"lane_change:{r}" for r in reasons.drop_null().to_pylist())
    return lc.filter(pc.is_null(reasons))


def _keep_samples(
    rec: Recording, index: TrackIndex, events: LaneChanges, cfg: SampleConfig, n_lc: int, dropped: Counter
) -> tuple[pa.Table, int]:
    """(usable keep-lane samples, number of candidates): cfg.num_keep, or as many as cfg.mix asks for
    beside n_lc lane-change samples, drawn without replacement from the candidates with the
    recording's seeded generator; counts the dropped ones into `dropped`."""
    if cfg.num_keep is not None:
        n_keep = int(cfg.num_keep)
    else:
        n_keep = int(round(n_lc * cfg.mix[0] / (cfg.mix[1] + cfg.mix[2])))
    cand = keep_lane_candidates(index, cfg, events)
    rng = _rng(cfg, rec.recording_id)
    if n_keep > len(cand):
        dropped["keep:too_few_candidates"] += n_keep - len(cand)
        n_keep = len(cand)
    pick = np.sort(rng.choice(cand, size=n_keep, replace=False)) if n_keep else np.zeros(0, dtype=np.int64)
    keep = make_samples(
        rec,
        index.agent[pick],
        index.time_of(index.frame[pick]),
        True,
        cfg,
        intention=np.zeros(len(pick), dtype=np.int8),
        kind="keep",
        index=index,
        events=events,
    )
    kr = keep.column("drop_reason")
    dropped.update(f"keep:{r}" for r in kr.drop_null().to_pylist())
    keep = keep.filter(pc.is_null(kr))
    return keep.append_column("lc_offset_s", pa.nulls(keep.num_rows, pa.float64())), int(len(cand))


def _phase_counts(table: pa.Table, offsets: np.ndarray) -> np.ndarray:
    """Usable lane-change samples per phase (seconds before the crossing)."""
    got = table.column("lc_offset_s").to_numpy(zero_copy_only=False)
    return np.array([int(np.sum(np.isclose(got, o))) for o in offsets])
