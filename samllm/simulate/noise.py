"""Camera-like tracking noise on simulated positions: seeded, per vehicle, smooth and correlated in time.

Real highD positions come from a drone camera and a tracker: a vehicle driving straight still shows a
lateral wander of about ±0.15 m (5th-95th percentile of the 2 s history around its mean), three times
SUMO's ±0.05 m (`lcSigma` wander only). `SimConfig.position_noise` adds that error to the written x and y
(not to the velocities, which highD derives from its smoothed tracks and SUMO gives cleanly).

Definition: Gaussian-filtered white noise. White N(0, 1) samples are convolved with a Gaussian kernel of
standard deviation s frames, normalised so the output has unit variance, then scaled to `std`. Its
autocorrelation at a lag of L frames is exp(-L^2 / (4 s^2)); with s = corr_frames / 2 the correlation at
`noise_corr_s` is exactly e^-1. Smooth (differentiable) noise, rather than AR(1) noise, because a
tracker's error drifts, it does not jump frame to frame, and because AR(1) noise at 25 Hz would move the
box centre back and forth across a lane marking many times during each lane change (the converter
assigns lanes from the box centre, so each crossing would be a lane change).

Two limits keep the noisy boxes consistent (`shape_noise`), both continuous in time so the noise stays
smooth: (1) lane ids stay SUMO's. The noise is clipped at CLIP_SIGMAS standard deviations and the lateral
noise is scaled down near a lane marking, by min(1, d / D) with d the noise-free box centre's distance to
the nearest marking and D just above the clip: the noisy centre then never crosses a marking the
noise-free one does not, so noise adds no lane changes (AR(1) noise, or unscaled noise, made up to a
quarter of all lane changes in trial runs flicker back within 1 s). It only acts within about 0.5 m of a
marking, i.e. around the crossing of a lane change. (2) Boxes never intersect: for every pair of vehicles
of a frame and carriageway the lateral noise of both is bounded by half their noise-free lateral gap plus
BOUND_SLOPE times their bumper gap along the road, so boxes that overlap along the road cannot be pushed
into each other across it (0.15 m noise made two vehicles side by side on 3.0 m lanes intersect).

Random numbers come from one `numpy.random.Generator` seeded by (seed, recording_id, NOISE_STREAM),
drawn vehicle by vehicle in a fixed order, so the same config gives the same noise; the demand's own
generator is left untouched, so switching noise on changes nothing else.
"""

from __future__ import annotations

import numpy as np

NOISE_STREAM = 0x6E6F6973  # "nois": keeps this generator's stream apart from the demand's
KERNEL_RADIUS = 4.0  # kernel half-width in kernel standard deviations (the rest of the Gaussian is < 1e-4)
CLIP_SIGMAS = 2.5  # noise beyond this many standard deviations is clipped (1.2 % of samples; std -1.5 %)
TAPER_MARGIN = 0.02  # m: the marking taper reaches full noise this far beyond the clip, so rounding to cm
#                      cannot put a noisy centre across a marking the noise-free one has not crossed
BOUND_SLOPE = 0.1  # m of lateral noise allowed per m of bumper gap along the road between two vehicles
BOUND_MARGIN = 0.03  # m of the noise-free lateral gap kept free (boxes are written rounded to cm)
BOUND_RELEASE = 1.0  # m of lateral noise allowed per m the two boxes already overlap across the road
BOUND_NEIGHBOURS = 12  # vehicles looked at on each side along the road (the bound acts within ~5 m)


def gaussian_kernel(corr_frames: float) -> np.ndarray:
    """Kernel whose filtered unit white noise has unit variance and correlation e^-1 at `corr_frames`.

    Args:
        corr_frames: correlation time in frames (> 0).
    """
    s = max(corr_frames / 2.0, 1e-6)
    radius = int(np.ceil(KERNEL_RADIUS * s))
    k = np.arange(-radius, radius + 1, dtype=np.float64)
    w = np.exp(-0.5 * (k / s) ** 2)
    return w / np.sqrt(np.sum(w * w))  # unit variance of the sum of independent unit samples


def correlated_noise(rng: np.random.Generator, n: int, std: float, corr_frames: float) -> np.ndarray:
    """`n` samples of stationary Gaussian noise of standard deviation `std` and correlation time
    `corr_frames` (frames; the autocorrelation is e^-1 at that lag).

    The white noise is padded by the kernel radius on both sides, so the first and last samples are as
    noisy as the middle ones (no edge effects at a track's ends).
    """
    if n <= 0:
        return np.zeros(0)
    w = gaussian_kernel(corr_frames)
    white = rng.standard_normal(n + len(w) - 1)
    return std * np.convolve(white, w, mode="valid")


def per_vehicle_noise(
    rng: np.random.Generator, starts: np.ndarray, ends: np.ndarray, std: float, corr_frames: float
) -> tuple[np.ndarray, np.ndarray]:
    """Independent x and y noise for each vehicle's run of rows.

    Args:
        rng: the noise generator (see the module docstring for its seed).
        starts, ends: row index ranges [start, end) of each vehicle, in a fixed (vehicle) order; rows are
            consecutive frames of that vehicle.
        std: standard deviation (m); corr_frames: correlation time (frames).

    Returns:
        (noise_x, noise_y), one value per row (m).
    """
    n = int(ends[-1]) if len(ends) else 0
    nx, ny = np.zeros(n), np.zeros(n)
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        nx[a:b] = correlated_noise(rng, b - a, std, corr_frames)
        ny[a:b] = correlated_noise(rng, b - a, std, corr_frames)
    return nx, ny


def shape_noise(
    nx: np.ndarray,
    ny: np.ndarray,
    std: float,
    frame: np.ndarray,
    carriageway: np.ndarray,
    x: np.ndarray,
    length: np.ndarray,
    y: np.ndarray,
    width: np.ndarray,
    markings: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Clip the noise and limit its lateral part so lanes stay SUMO's and boxes never intersect.

    Args:
        nx, ny: raw noise per row (m).
        std: its standard deviation (m).
        frame, carriageway: per row; pairs are only formed within one frame and carriageway.
        x, length: noise-free box centre along the road and box length (m).
        y, width: noise-free box centre across the road (m, any frame with y across the road) and width.
        markings: lateral positions of every lane marking in the same frame as `y` (m).

    Returns:
        (nx, ny) to add to x and y (see the module docstring for the two rules).
    """
    clip = CLIP_SIGMAS * std
    nx, ny = np.clip(nx, -clip, clip), np.clip(ny, -clip, clip)
    marks = np.sort(np.asarray(markings, dtype=np.float64))
    k = np.clip(np.searchsorted(marks, y), 1, len(marks) - 1)
    d = np.minimum(np.abs(y - marks[k - 1]), np.abs(y - marks[k]))
    ny = ny * np.minimum(1.0, d / (clip + TAPER_MARGIN))

    n = len(x)
    if n > 1:
        order = np.lexsort((x, carriageway, frame))
        f, c, xs = frame[order], carriageway[order], (x + nx)[order]  # gaps between the noisy boxes
        half_l, ys, half_w = length[order] / 2, y[order], width[order] / 2
        bound = np.full(n, np.inf)
        for off in range(1, min(BOUND_NEIGHBOURS, n - 1) + 1):
            same = (f[off:] == f[:-off]) & (c[off:] == c[:-off])
            gap_long = np.abs(xs[off:] - xs[:-off]) - half_l[off:] - half_l[:-off]
            gap_lat = np.abs(ys[off:] - ys[:-off]) - half_w[off:] - half_w[:-off]
            b = (
                np.maximum(0.0, gap_lat - BOUND_MARGIN) / 2
                + BOUND_SLOPE * np.maximum(0.0, gap_long)
                + BOUND_RELEASE * np.maximum(0.0, -gap_lat)
            )
            b = np.where(same, b, np.inf)
            bound[off:] = np.minimum(bound[off:], b)
            bound[:-off] = np.minimum(bound[:-off], b)
        limit = np.empty(n)
        limit[order] = bound
        ny = np.clip(ny, -limit, limit)
    return nx, ny
