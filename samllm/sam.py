"""Sinusoidal Acceleration Model (SAM) variants: evaluation, derivatives and batched least-squares fitting.

All curves live in the target frame (origin at the target at the insertion point t = 0, x along the
carriageway's direction of travel, +y to the driver's left, metres) with t in seconds after t = 0.
Parameters are always `params[..., 4] = (W, D, v0, dvx)`: W lateral displacement (m, signed: + left),
D manoeuvre duration (s), v0 lateral velocity parameter (m/s, signed), dvx longitudinal speed change over
D (m/s). The longitudinal speed at t = 0, vx0 (m/s), is known and not a parameter.

Every model has the form  y(t) = a(W, D, v0)·t + c(W, D, v0)·sin(k·t/D)  on 0 <= t <= D:

- ``"paper"``: the paper's equation 3 verbatim, a = v0, c = (W - 2·v0·D)/π, k = π/2. As printed it gives
  y(0) = 0, y'(0) = W/(2D), y''(0) = 0, y'(D) = v0, y(D) = v0·D + (W - 2·v0·D)/π and y''(D) != 0 unless
  W = 2·v0·D: v0 is the lateral speed at t = D and W is not the displacement (see docs in README).
- ``"consistent"``: a = W/D, c = (v0·D - W)/π, k = π. Meets the conditions the paper states: y(0) = 0,
  y'(0) = v0, y''(0) = y''(D) = 0, y(D) = W; its end speed is y'(D) = 2W/D - v0 (zero for v0 = 2W/D, which
  is exactly the second half of a classical SAM lane change of duration 2D and displacement 2W).
- ``"consistent_2pi"``: a = W/D, c = (v0·D - W)/(2π), k = 2π. y(0) = 0, y'(0) = y'(D) = v0, y(D) = W,
  y''(0) = y''(D) = 0.

After t = D the manoeuvre is over: y holds y(D) (lateral speed and acceleration 0) and x continues at the
constant speed vx0 + dvx. Longitudinally, for t <= D, v_x(t) = vx0 + dvx·t/D (the paper's equation 4), so
x(t) = vx0·t + dvx·t²/(2D). Times t < 0 are outside the model: x = vx0·t, y = 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from samllm.errors import SamllmError
from samllm.vocab import SAM_PARAMS

PARAM_NAMES = SAM_PARAMS  # samllm.vocab
#: Default box bounds (lower, upper) per parameter; W and v0 are signed (+ = to the driver's left).
DEFAULT_BOUNDS = np.array([[-8.0, 0.5, -4.0, -15.0], [8.0, 10.0, 4.0, 15.0]])
#: The model `samllm dataset` fits by default; chosen by the fit report (see README "SAM fitting").
DEFAULT_MODEL = "consistent"


@dataclass(frozen=True)
class SamModel:
    """One SAM variant: y = a·t + c·sin(k·t/D), with the partial derivatives of a and c.

    `coef(W, D, v0)` returns (a, c, (da/dW, da/dD, da/dv0), (dc/dW, dc/dD, dc/dv0)).
    """

    name: str
    k: float
    coef: Callable
    description: str


def _paper_coef(w, d, v0):
    z = np.zeros_like(w)
    one = np.ones_like(w)
    return v0, (w - 2 * v0 * d) / np.pi, (z, z, one), (one / np.pi, -2 * v0 / np.pi, -2 * d / np.pi)


def _consistent_coef(w, d, v0):
    z = np.zeros_like(w)
    return (
        w / d,
        (v0 * d - w) / np.pi,
        (1 / d, -w / d**2, z),
        (-np.ones_like(w) / np.pi, v0 / np.pi, d / np.pi),
    )


def _consistent_2pi_coef(w, d, v0):
    z = np.zeros_like(w)
    tp = 2 * np.pi
    return w / d, (v0 * d - w) / tp, (1 / d, -w / d**2, z), (-np.ones_like(w) / tp, v0 / tp, d / tp)


MODELS: dict[str, SamModel] = {
    "paper": SamModel(
        "paper",
        np.pi / 2,
        _paper_coef,
        "the paper's eq. 3 verbatim: y = v0 t + (W - 2 v0 D)/pi sin(pi t / 2D); y'(0) = W/2D, y'(D) = v0",
    ),
    "consistent": SamModel(
        "consistent",
        np.pi,
        _consistent_coef,
        "y = W t/D + (v0 D - W)/pi sin(pi t / D); y(0)=0, y'(0)=v0, y''(0)=y''(D)=0, y(D)=W",
    ),
    "consistent_2pi": SamModel(
        "consistent_2pi",
        2 * np.pi,
        _consistent_2pi_coef,
        "y = W t/D + (v0 D - W)/(2 pi) sin(2 pi t / D); y(0)=0, y'(0)=y'(D)=v0, y''(0)=y''(D)=0, y(D)=W",
    ),
}


def get_model(name: str) -> SamModel:
    """The model called `name`, or a SamllmError listing the known names."""
    try:
        return MODELS[name]
    except KeyError:
        raise SamllmError(f"unknown SAM model {name!r}; known: {', '.join(MODELS)}") from None


def _broadcast(params: np.ndarray, t: np.ndarray, vx0) -> tuple[np.ndarray, ...]:
    p = np.atleast_2d(np.asarray(params, dtype=np.float64))
    if p.shape[-1] != 4:
        raise SamllmError(f"SAM params must have 4 columns (W, D, v0, dvx), got shape {p.shape}")
    t = np.asarray(t, dtype=np.float64)
    t = np.broadcast_to(t, (p.shape[0], t.shape[-1])) if t.ndim <= 1 else t
    v = np.broadcast_to(np.asarray(vx0, dtype=np.float64).reshape(-1, 1), (p.shape[0], 1))
    w, d, v0, dvx = (p[:, i : i + 1] for i in range(4))
    return w, d, v0, dvx, t, v


def lateral(model: str, params: np.ndarray, t: np.ndarray, derivative: int = 0) -> np.ndarray:
    """y(t) (m), y'(t) (m/s) or y''(t) (m/s²) for `derivative` 0, 1, 2.

    Args:
        model: a name in MODELS.
        params: [n, 4] (W, D, v0, dvx); a single [4] row is accepted.
        t: [m] times shared by all samples, or [n, m] (s after the insertion point).
        derivative: 0, 1 or 2.

    Returns:
        [n, m] array. After D the value is held (derivatives 0); before 0 it is 0.
    """
    m = get_model(model)
    w, d, v0, _, t, _ = _broadcast(params, t, 0.0)
    a, c, _, _ = m.coef(w, d, v0)
    tc = np.clip(t, 0.0, d)
    u = m.k * tc / d
    if derivative == 0:
        y = a * tc + c * np.sin(u)
    elif derivative == 1:
        y = a + c * np.cos(u) * m.k / d
    elif derivative == 2:
        y = -c * np.sin(u) * (m.k / d) ** 2
    else:
        raise SamllmError(f"derivative must be 0, 1 or 2, got {derivative}")
    if derivative:
        y = np.where((t < 0) | (t > d), 0.0, y)
    return np.where(t < 0, 0.0, y)


def longitudinal(params: np.ndarray, t: np.ndarray, vx0, derivative: int = 0) -> np.ndarray:
    """x(t) (m), v_x(t) (m/s) or a_x(t) (m/s²): speed ramps linearly by dvx over D, constant after.

    Args:
        params: [n, 4] (W, D, v0, dvx).
        t: [m] or [n, m] times (s).
        vx0: [n] or scalar speed along the target x axis at t = 0 (m/s).
        derivative: 0, 1 or 2.
    """
    _, d, _, dvx, t, v = _broadcast(params, t, vx0)
    tc = np.clip(t, 0.0, d)
    if derivative == 0:
        x = v * tc + dvx * tc**2 / (2 * d) + (v + dvx) * np.maximum(t - d, 0.0)
        return np.where(t < 0, v * t, x)
    if derivative == 1:
        return np.where(t < 0, v, v + dvx * tc / d)
    if derivative == 2:
        return np.where((t < 0) | (t > d), 0.0, dvx / d + 0 * t)
    raise SamllmError(f"derivative must be 0, 1 or 2, got {derivative}")


def evaluate(
    model: str, params: np.ndarray, t: np.ndarray, vx0, derivative: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of SAM trajectories in the target frame, each [n, m].

    Args:
        model: a name in MODELS.
        params: [n, 4] (W, D, v0, dvx) or one [4] row.
        t: [m] (shared) or [n, m] times in seconds after the insertion point.
        vx0: [n] or scalar speed along x at t = 0 (m/s).
        derivative: 0 positions (m), 1 velocities (m/s), 2 accelerations (m/s²).
    """
    return longitudinal(params, t, vx0, derivative), lateral(model, params, t, derivative)


def _lateral_jac(m: SamModel, w, d, v0, t):
    """y and dy/d(W, D, v0) for [n, m] times, with the hold after D (chain rule through t = min(t, D))."""
    a, c, da, dc = m.coef(w, d, v0)
    after = t > d
    tc = np.clip(t, 0.0, d)
    u = m.k * tc / d
    s, co = np.sin(u), np.cos(u)
    y = a * tc + c * s
    jw = da[0] * tc + dc[0] * s
    jv = da[2] * tc + dc[2] * s
    # Before D: partial through u = k t / D. After D: y(D) = a D + c sin(k),
    # so d/dD = a + da/dD D + dc/dD sin k.
    jd_before = da[1] * tc + dc[1] * s - c * co * m.k * tc / d**2
    jd_after = a + da[1] * d + dc[1] * np.sin(m.k)
    jd = np.where(after, jd_after, jd_before)
    return y, np.stack([jw, jd, jv], axis=-1)


@dataclass
class FitResult:
    """Result of `fit` for n samples.

    Attributes:
        model: model name.
        params: [n, 4] fitted (W, D, v0, dvx).
        rmse: [n] lateral RMSE over the window (m) - the quantity the paper minimises (eq. 5).
        rmse_x: [n] longitudinal RMSE (m) with the fitted dvx.
        success: [n] converged to finite parameters.
        n_iter: [n] iterations used.
    """

    model: str
    params: np.ndarray
    rmse: np.ndarray
    rmse_x: np.ndarray
    success: np.ndarray
    n_iter: np.ndarray


def initial_guess(model: str, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Data-driven start (W, D, v0) [n, 3] from the measured lateral motion.

    The lateral speed at the start (first 0.2 s) gives the initial speed, the final offset gives the
    remaining displacement, and D is the settling time after which y stays within 3 % of that offset
    (at least 1 s).
    """
    t = np.broadcast_to(t, y.shape)
    n_first = max(2, int(np.searchsorted(t[0], t[0, 0] + 0.2)) + 1)
    vy_start = np.polyfit(t[0, :n_first], y[:, :n_first].T, 1)[0] if y.shape[1] > 1 else np.zeros(len(y))
    y_end = y[:, -1]
    tail = max(2, y.shape[1] // 10)
    vy_end = (y[:, -1] - y[:, -tail]) / np.maximum(t[:, -1] - t[:, -tail], 1e-9)
    # Settling time: after it y stays within 3 % of its final value (the curve is held after D).
    far = np.abs(y - y_end[:, None]) > 0.03 * np.abs(y_end)[:, None] + 1e-3
    last_far = y.shape[1] - 1 - np.argmax(far[:, ::-1], axis=1)
    last_far = np.where(far.any(axis=1), np.minimum(last_far + 1, y.shape[1] - 1), 0)
    d0 = np.clip(t[np.arange(len(y)), last_far], 1.0, 8.0)
    if model == "paper":
        # Initial lateral speed is W/(2D); v0 is the speed at D.
        return np.stack([2 * d0 * vy_start, d0, vy_end], axis=1)
    return np.stack([y_end, d0, vy_start], axis=1)


def _basis(m: SamModel, d: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a fixed D, y is linear in (W, v0): y = W·bW(t) + v0·bV(t) (hold after D included)."""
    z = np.zeros_like(d)
    _, _, da, dc = m.coef(z, d, z)
    tc = np.minimum(np.maximum(t, 0.0), d)
    s = np.sin(m.k * tc / d)
    return da[0] * tc + dc[0] * s, da[2] * tc + dc[2] * s


def grid_start(
    model: str, t: np.ndarray, y: np.ndarray, bounds: np.ndarray | None = None, n_grid: int = 96
) -> np.ndarray:
    """Global start (W, D, v0) [n, 3]: for each D on a geometric grid, (W, v0) by linear least squares.

    Because y is linear in (W, v0) once D is fixed, the best (W, v0) for every grid D and every sample
    is a 2×2 solve; the best grid point (refined by a parabola through its neighbours) avoids the local
    minima a single data-driven start falls into when the curve overshoots. W and v0 are clipped to the
    bounds (an approximation of the constrained optimum that the LM polish then corrects).
    """
    m = get_model(model)
    b = DEFAULT_BOUNDS if bounds is None else np.asarray(bounds, dtype=np.float64)
    y = np.atleast_2d(np.asarray(y, dtype=np.float64))
    t = np.asarray(t, dtype=np.float64)
    shared = t.ndim == 1 or bool(np.all(t == t[:1]))
    t_row = t if t.ndim == 1 else t[0]
    grid = np.geomspace(b[0, 1], b[1, 1], n_grid)
    yy = np.einsum("ij,ij->i", y, y)
    if shared:
        bw, bv = _basis(m, grid[:, None], t_row[None, :])  # [G, m]
        a11, a12, a22 = (bw * bw).sum(1), (bw * bv).sum(1), (bv * bv).sum(1)
        r1, r2 = y @ bw.T, y @ bv.T  # [n, G]
    else:
        t = np.broadcast_to(t, y.shape)
        bw, bv = _basis(m, grid[None, :, None], t[:, None, :])  # [n, G, m]
        a11, a12, a22 = (bw * bw).sum(2), (bw * bv).sum(2), (bv * bv).sum(2)
        r1, r2 = np.einsum("nm,ngm->ng", y, bw), np.einsum("nm,ngm->ng", y, bv)
    det = a11 * a22 - a12**2
    det = np.where(np.abs(det) < 1e-12, 1e-12, det)
    w = np.clip((a22 * r1 - a12 * r2) / det, b[0, 0], b[1, 0])
    v = np.clip((a11 * r2 - a12 * r1) / det, b[0, 2], b[1, 2])
    cost = yy[:, None] - 2 * (w * r1 + v * r2) + w * w * a11 + 2 * w * v * a12 + v * v * a22
    g = np.argmin(cost, axis=1)
    rows = np.arange(len(y))
    gi = np.clip(g, 1, n_grid - 2)
    c0, c1, c2 = cost[rows, gi - 1], cost[rows, gi], cost[rows, gi + 1]
    # Parabola through the three points in log D (the grid is geometric, so they are equally spaced).
    denom = c0 - 2 * c1 + c2
    shift = np.where(denom > 0, 0.5 * (c0 - c2) / np.where(denom > 0, denom, 1.0), 0.0)
    shift = np.where(g == gi, np.clip(shift, -1.0, 1.0), 0.0)
    log_step = np.log(grid[1] / grid[0])
    d = np.clip(grid[g] * np.exp(shift * log_step), b[0, 1], b[1, 1])
    return np.column_stack([w[rows, g], d, v[rows, g]])


def fit(
    model: str,
    t: np.ndarray,
    y: np.ndarray,
    x: np.ndarray,
    vx0,
    bounds: np.ndarray | None = None,
    p0: np.ndarray | None = None,
    start: str = "grid",
    max_iter: int = 40,
    tol: float = 1e-8,
) -> FitResult:
    """Batched least-squares fit of (W, D, v0) to y and then dvx to x, for all samples at once.

    Lateral: a global start (`grid_start`, or the data-driven `initial_guess` with start="data"), then
    projected Levenberg-Marquardt on Σ (y - y_SAM)² (paper eq. 5) with analytic Jacobians: one 3×3 solve
    per sample per iteration, all samples vectorised. Longitudinal: x - vx0·t is linear in dvx once D is
    known, so dvx is its closed-form least-squares value (clipped to the bounds).

    Args:
        model: a name in MODELS.
        t: [m] (shared) or [n, m] times after the insertion point (s), t > 0.
        y, x: [n, m] ground truth in the target frame (m).
        vx0: [n] speed along x at t = 0 (m/s).
        bounds: [2, 4] lower/upper bounds for (W, D, v0, dvx); DEFAULT_BOUNDS if None.
        p0: [n, 3] start (W, D, v0); overrides `start`.
        start: "grid" (default) or "data".
        max_iter: LM iteration cap.
        tol: relative cost decrease below which a sample counts as converged.
    """
    m = get_model(model)
    y = np.atleast_2d(np.asarray(y, dtype=np.float64))
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    n = y.shape[0]
    t_in = np.asarray(t, dtype=np.float64)
    t = np.broadcast_to(t_in, y.shape)
    vx0 = np.broadcast_to(np.asarray(vx0, dtype=np.float64), (n,))
    b = DEFAULT_BOUNDS if bounds is None else np.asarray(bounds, dtype=np.float64)
    if p0 is not None:
        p = np.asarray(p0, dtype=np.float64).copy()
    elif start == "grid":
        p = grid_start(model, t_in, y, b)
    elif start == "data":
        p = initial_guess(model, t, y)
    else:
        raise SamllmError(f"start must be 'grid' or 'data', got {start!r}")
    p, cost, active, n_iter = _levenberg_marquardt(m, t, y, np.clip(p, b[0, :3], b[1, :3]), b, max_iter, tol)
    dvx, rmse_x = _fit_dvx(t, x, vx0, p[:, 1:2], b)
    params = np.column_stack([p, dvx])
    rmse = np.sqrt(cost / y.shape[1])
    success = np.isfinite(params).all(axis=1) & np.isfinite(rmse) & (~active | (max_iter == 0))
    return FitResult(model, params, rmse, rmse_x, success, n_iter)


def _levenberg_marquardt(
    m: SamModel, t: np.ndarray, y: np.ndarray, p: np.ndarray, b: np.ndarray, max_iter: int, tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Projected LM on Σ (y - y_SAM)² from the start p [n, 3] (modified in place), every sample at once.

    Returns:
        (p [n, 3] (W, D, v0), cost [n] (m²), still active [n] (not converged), iterations [n]).
    """
    n = len(y)
    lo, hi = b[0, :3], b[1, :3]
    lam = np.full(n, 1e-3)
    active = np.ones(n, dtype=bool)
    n_iter = np.zeros(n, dtype=np.int32)

    def cost_jac(pp, idx):
        yy, jj = _lateral_jac(m, pp[:, 0:1], pp[:, 1:2], pp[:, 2:3], t[idx])
        r = yy - y[idx]
        return r, jj, np.einsum("ij,ij->i", r, r)

    r, jac, cost = cost_jac(p, np.arange(n))
    eye = np.eye(3)
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if not len(idx):
            break
        n_iter[idx] += 1
        jj, rr = jac[idx], r[idx]
        jtj = np.matmul(jj.transpose(0, 2, 1), jj)
        g = np.matmul(jj.transpose(0, 2, 1), rr[:, :, None])
        diag = np.maximum(np.einsum("nii->ni", jtj), 1e-9)
        step = np.linalg.solve(jtj + (lam[idx, None] * diag)[:, :, None] * eye, -g)[:, :, 0]
        p_new = np.clip(p[idx] + step, lo, hi)
        r_new, jac_new, cost_new = cost_jac(p_new, idx)
        better = np.isfinite(cost_new) & (cost_new < cost[idx])
        gain = np.where(better, (cost[idx] - cost_new) / np.maximum(cost[idx], 1e-300), 0.0)
        moved = np.max(np.abs(p_new - p[idx]) / (np.abs(p[idx]) + 1e-3), axis=1)
        acc = idx[better]
        p[acc], r[acc], jac[acc], cost[acc] = p_new[better], r_new[better], jac_new[better], cost_new[better]
        lam[idx] = np.where(better, np.maximum(lam[idx] / 3.0, 1e-9), np.minimum(lam[idx] * 4.0, 1e9))
        done = (better & (gain < tol)) | (moved < 1e-10) | (lam[idx] >= 1e9)
        done |= cost[idx] < 1e-20 * y.shape[1]
        active[idx[done]] = False
    return p, cost, active, n_iter


def _fit_dvx(
    t: np.ndarray, x: np.ndarray, vx0: np.ndarray, d: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(dvx [n] (m/s), longitudinal RMSE [n] (m)): the closed-form least-squares dvx for durations d [n, 1]
    (s), clipped to the bounds."""
    tc = np.clip(t, 0.0, d)
    # x - vx0 t = dvx · g(t; D), g = t²/(2D) before D and D/2 + (t - D) after.
    gx = tc**2 / (2 * d) + np.maximum(t - d, 0.0)
    resid_x = x - vx0[:, None] * t
    dvx = np.einsum("ij,ij->i", gx, resid_x) / np.maximum(np.einsum("ij,ij->i", gx, gx), 1e-12)
    dvx = np.clip(dvx, b[0, 3], b[1, 3])
    return dvx, np.sqrt(np.mean((resid_x - dvx[:, None] * gx) ** 2, axis=1))


def fit_scipy(
    model: str,
    t: np.ndarray,
    y: np.ndarray,
    x: np.ndarray,
    vx0,
    bounds: np.ndarray | None = None,
    start: str = "grid",
) -> FitResult:
    """Reference fit: scipy.optimize.least_squares (trust-region reflective) called once per sample.

    Same objective, bounds, start (`start` as in `fit`) and closed-form dvx as `fit`; slow, for
    benchmarks and tests.
    """
    from scipy.optimize import least_squares

    m = get_model(model)
    y = np.atleast_2d(np.asarray(y, dtype=np.float64))
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    n = y.shape[0]
    t = np.broadcast_to(np.asarray(t, dtype=np.float64), y.shape)
    b = DEFAULT_BOUNDS if bounds is None else np.asarray(bounds, dtype=np.float64)
    p0 = grid_start(model, t, y, b) if start == "grid" else initial_guess(model, t, y)
    p0 = np.clip(p0, b[0, :3], b[1, :3])
    out = np.zeros((n, 3))
    ok = np.zeros(n, dtype=bool)
    nit = np.zeros(n, dtype=np.int32)
    for i in range(n):
        ti, yi = t[i : i + 1], y[i]

        def resid(q, ti=ti, yi=yi):
            return _lateral_jac(m, q[0:1, None], q[1:2, None], q[2:3, None], ti)[0][0] - yi

        def jac(q, ti=ti):
            return _lateral_jac(m, q[0:1, None], q[1:2, None], q[2:3, None], ti)[1][0]

        sol = least_squares(resid, p0[i], jac=jac, bounds=(b[0, :3], b[1, :3]), method="trf", x_scale="jac")
        out[i], ok[i], nit[i] = sol.x, sol.success, sol.nfev
    res = fit(model, t, y, x, vx0, bounds=b, p0=out, max_iter=0)
    res.success, res.n_iter = ok, nit
    return res
