"""SAM variants: boundary properties, derivatives, continuation after D, batched fitting vs scipy."""

from __future__ import annotations

import numpy as np
import pytest

from samllm import sam
from samllm.errors import SamllmError

W, D, V0, DVX, VX0 = 1.8, 2.5, 1.1, -0.6, 30.0
P = np.array([[W, D, V0, DVX]])
T_WIN = np.arange(1, 101) / 25.0


def at(model: str, t: float, derivative: int = 0) -> float:
    return float(sam.lateral(model, P, np.array([t]), derivative)[0, 0])


def test_paper_formula_as_printed_does_not_meet_its_stated_conditions():
    eps = 1e-9
    assert at("paper", 0.0) == pytest.approx(0.0, abs=1e-12)
    assert at("paper", 0.0, 1) == pytest.approx(W / (2 * D))  # not v0
    assert at("paper", 0.0, 2) == pytest.approx(0.0, abs=1e-12)
    assert at("paper", D - eps, 1) == pytest.approx(V0, abs=1e-6)  # v0 is the speed at D
    assert at("paper", D) == pytest.approx(V0 * D + (W - 2 * V0 * D) / np.pi)  # not W
    expected_ayd = -(W - 2 * V0 * D) * np.pi / (4 * D**2)
    assert at("paper", D - eps, 2) == pytest.approx(expected_ayd, rel=1e-6)
    assert abs(expected_ayd) > 0.05


def test_consistent_variants_meet_the_boundary_conditions():
    eps = 1e-9
    for model, end_speed in (("consistent", 2 * W / D - V0), ("consistent_2pi", V0)):
        assert at(model, 0.0) == pytest.approx(0.0, abs=1e-12)
        assert at(model, 0.0, 1) == pytest.approx(V0)
        assert at(model, 0.0, 2) == pytest.approx(0.0, abs=1e-12)
        assert at(model, D - eps, 2) == pytest.approx(0.0, abs=1e-6)
        assert at(model, D) == pytest.approx(W)
        assert at(model, D - eps, 1) == pytest.approx(end_speed, abs=1e-6)


def test_consistent_with_v0_2w_over_d_is_the_second_half_of_classical_sam():
    w_full, d_full = 3.75, 5.0
    s = np.linspace(d_full / 2, d_full, 51)
    classical = w_full * s / d_full - w_full / (2 * np.pi) * np.sin(2 * np.pi * s / d_full)
    p = np.array([[w_full / 2, d_full / 2, 2 * (w_full / 2) / (d_full / 2), 0.0]])
    y = sam.lateral("consistent", p, s - d_full / 2)[0]
    np.testing.assert_allclose(y, classical - w_full / 2, atol=1e-12)


@pytest.mark.parametrize("model", list(sam.MODELS))
def test_derivatives_match_finite_differences(model):
    t = np.linspace(0.1, D - 0.1, 40)
    h = 1e-5
    for k in (1, 2):
        num = (sam.lateral(model, P, t + h, k - 1) - sam.lateral(model, P, t - h, k - 1)) / (2 * h)
        np.testing.assert_allclose(sam.lateral(model, P, t, k), num, atol=1e-5)
        xn = (sam.longitudinal(P, t + h, VX0, k - 1) - sam.longitudinal(P, t - h, VX0, k - 1)) / (2 * h)
        np.testing.assert_allclose(sam.longitudinal(P, t, VX0, k), xn, atol=1e-5)


@pytest.mark.parametrize("model", list(sam.MODELS))
def test_after_d_the_lane_change_is_over(model):
    t = np.array([D, D + 0.5, D + 3.0])
    x, y = sam.evaluate(model, P, t, VX0)
    np.testing.assert_allclose(y[0], at(model, D))
    assert np.all(sam.lateral(model, P, t[1:], 1) == 0) and np.all(sam.lateral(model, P, t[1:], 2) == 0)
    x_d = VX0 * D + DVX * D / 2
    np.testing.assert_allclose(x[0], x_d + (VX0 + DVX) * (t - D))
    np.testing.assert_allclose(sam.longitudinal(P, t[1:], VX0, 1)[0], VX0 + DVX)


def test_evaluate_is_batched_over_samples_and_times():
    params = np.array([[1.0, 2.0, 0.5, 0.0], [-1.5, 3.0, -0.8, 1.0], [2.0, 4.0, 1.0, -1.0]])
    x, y = sam.evaluate("consistent", params, T_WIN, np.array([20.0, 25.0, 30.0]))
    assert x.shape == y.shape == (3, 100)
    for i in range(3):
        xi, yi = sam.evaluate("consistent", params[i], T_WIN, [20.0, 25.0, 30.0][i])
        np.testing.assert_allclose(x[i], xi[0])
        np.testing.assert_allclose(y[i], yi[0])


def _true_params(model: str, n: int, rng: np.random.Generator) -> np.ndarray:
    sign = rng.choice([-1.0, 1.0], n)
    p = np.column_stack(
        [
            rng.uniform(1.0, 2.5, n) * sign,
            rng.uniform(1.5, 3.5, n),
            rng.uniform(0.5, 1.5, n) * sign,
            rng.uniform(-2, 2, n),
        ]
    )
    if model == "paper":  # v0 is the end speed there: small
        p[:, 2] = rng.uniform(0.0, 0.3, n) * sign
    return p


@pytest.mark.parametrize("model", list(sam.MODELS))
def test_fit_recovers_known_parameters(model):
    rng = np.random.default_rng(1)
    true = _true_params(model, 300, rng)
    vx0 = rng.uniform(20, 35, 300)
    x, y = sam.evaluate(model, true, T_WIN, vx0)
    res = sam.fit(model, T_WIN, y, x, vx0)
    assert res.success.all()
    err = np.abs(res.params - true).max(axis=1)
    assert np.mean(err < 1e-5) > 0.99
    assert np.median(res.rmse) < 1e-8 and np.median(res.rmse_x) < 1e-8


@pytest.mark.parametrize("model", list(sam.MODELS))
def test_noisy_fit_reaches_the_noise_floor_and_matches_scipy(model):
    rng = np.random.default_rng(2)
    true = _true_params(model, 60, rng)
    vx0 = rng.uniform(20, 35, 60)
    x, y = sam.evaluate(model, true, T_WIN, vx0)
    y_noisy = y + rng.normal(0, 0.02, y.shape)
    res = sam.fit(model, T_WIN, y_noisy, x, vx0)
    truth_rmse = np.sqrt(np.mean((y_noisy - y) ** 2, axis=1))
    assert np.all(res.rmse <= truth_rmse + 1e-9)  # at least as good as the truth: no local minimum
    y = y_noisy
    ref = sam.fit_scipy(model, T_WIN, y, x, vx0)
    np.testing.assert_allclose(res.rmse, ref.rmse, atol=1e-5)


def test_data_start_alone_falls_into_local_minima_the_grid_start_avoids():
    rng = np.random.default_rng(3)
    n = 400
    true = _true_params("consistent", n, rng)
    x, y = sam.evaluate("consistent", true, T_WIN, 30.0)
    y = y + rng.normal(0, 0.02, y.shape)
    grid = sam.fit("consistent", T_WIN, y, x, np.full(n, 30.0))
    data = sam.fit("consistent", T_WIN, y, x, np.full(n, 30.0), start="data")
    assert np.mean(grid.rmse > 0.025) < 0.01
    assert np.mean(data.rmse > 0.025) > 0.03


def test_bounds_are_respected():
    x, y = sam.evaluate("consistent", np.array([[3.0, 2.0, 3.0, 0.0]]), T_WIN, 30.0)
    b = sam.DEFAULT_BOUNDS.copy()
    b[1, 0] = 2.0
    res = sam.fit("consistent", T_WIN, y, x, [30.0], bounds=b)
    assert res.params[0, 0] <= 2.0 + 1e-12
    assert res.rmse[0] > 0.1


def test_errors():
    with pytest.raises(SamllmError, match="unknown SAM model"):
        sam.evaluate("nope", P, T_WIN, VX0)
    with pytest.raises(SamllmError, match="4 columns"):
        sam.evaluate("paper", np.zeros((2, 3)), T_WIN, VX0)
    with pytest.raises(SamllmError, match="derivative"):
        sam.lateral("paper", P, T_WIN, 3)
    with pytest.raises(SamllmError, match="start"):
        sam.fit("paper", T_WIN, np.zeros((1, 100)), np.zeros((1, 100)), [1.0], start="bad")
