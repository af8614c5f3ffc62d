"""Unit tests of jcmm_viz.motion: Eqn 10 (sphere), Eqn 11-12 (speed model), resampling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from jcmm_viz.motion import (
    SpeedModel,
    effective_sample_size,
    normalise_log_weights,
    sphere_push,
    systematic_resample,
)

# ----------------------------------------------------------------------------- Eqn 10

coords = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)


@settings(max_examples=150, deadline=None)
@given(
    points=arrays(np.float64, st.tuples(st.integers(1, 8), st.just(3)), elements=coords),
    centre=arrays(np.float64, (3,), elements=coords),
    radius=st.floats(1.0, 1e3),
)
def test_sphere_push_puts_points_on_the_sphere_keeping_direction(points, centre, radius) -> None:
    offset = points - centre
    norm = np.linalg.norm(offset, axis=1)
    pushed = sphere_push(points, centre, radius)
    assert pushed.shape == points.shape
    new_offset = pushed - centre
    np.testing.assert_allclose(np.linalg.norm(new_offset, axis=1), radius, rtol=1e-9)
    regular = norm >= 1e-6
    np.testing.assert_allclose(
        new_offset[regular] / radius,
        offset[regular] / norm[regular, None],
        atol=1e-9,
    )


def test_sphere_push_exact_values_and_broadcast_centres() -> None:
    points = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, -2.0]])
    np.testing.assert_allclose(
        sphere_push(points, np.zeros(3), 10.0), [[6.0, 8.0, 0.0], [0.0, 0.0, -10.0]]
    )
    # One centre per point.
    centres = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(
        sphere_push(points, centres, 1.0),
        [[1.0 + 2 / np.sqrt(14), 1.0 + 3 / np.sqrt(14), 1.0 - 1 / np.sqrt(14)], [0.0, 0.0, 0.0]],
        atol=1e-12,
    )
    # A single (3,) point.
    np.testing.assert_allclose(sphere_push([0.0, 5.0, 0.0], [0.0, 1.0, 0.0], 2.0), [0.0, 3.0, 0.0])


def test_sphere_push_point_at_the_centre() -> None:
    centre = np.array([10.0, -20.0, 30.0])
    points = np.array([centre, centre + [0.0, 0.0, 1.0], centre])
    out = sphere_push(points, centre, 5.0)
    # Without a generator the direction is +x.
    np.testing.assert_allclose(out, [centre + [5, 0, 0], centre + [0, 0, 5], centre + [5, 0, 0]])
    out_rng = sphere_push(points, centre, 5.0, rng=np.random.default_rng(0))
    assert np.isfinite(out_rng).all()
    np.testing.assert_allclose(np.linalg.norm(out_rng - centre, axis=1), 5.0, rtol=1e-12)
    np.testing.assert_allclose(out_rng[1], centre + [0, 0, 5])
    # Two degenerate points get independent random directions.
    assert not np.allclose(out_rng[0], out_rng[2])
    again = sphere_push(points, centre, 5.0, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(out_rng, again)
    single = sphere_push(centre, centre, 2.0)
    np.testing.assert_allclose(single, centre + [2, 0, 0])
    # The input is not modified.
    np.testing.assert_array_equal(points[0], centre)


# ----------------------------------------------------------------------------- resampling


def assert_systematic(weights: np.ndarray, m: int, idx: np.ndarray) -> None:
    weights = np.asarray(weights, dtype=np.float64)
    weights = weights / weights.sum()
    assert idx.shape == (m,)
    assert np.issubdtype(idx.dtype, np.integer)
    assert idx.min() >= 0 and idx.max() < weights.size
    assert np.all(np.diff(idx) >= 0)
    counts = np.bincount(idx, minlength=weights.size)
    expected = m * weights
    assert np.all(counts >= np.floor(expected - 1e-9)), (counts, expected)
    assert np.all(counts <= np.ceil(expected + 1e-9)), (counts, expected)
    assert np.all(counts[weights == 0] == 0)


@pytest.mark.parametrize("seed", range(20))
def test_systematic_resample_invariants(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 60))
    m = int(rng.integers(1, 200))
    weights = rng.exponential(size=n) ** 3
    weights[rng.random(n) < 0.3] = 0.0
    if weights.sum() == 0:
        weights[0] = 1.0
    weights /= weights.sum()
    idx = systematic_resample(weights, m, rng=np.random.default_rng(seed + 100))
    assert_systematic(weights, m, idx)


def test_systematic_resample_uniform_weights_is_a_permutation() -> None:
    idx = systematic_resample(np.full(10, 0.1), 10, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(idx, np.arange(10))
    idx = systematic_resample(np.full(4, 0.25), 12, rng=np.random.default_rng(1))
    np.testing.assert_array_equal(idx, np.repeat(np.arange(4), 3))


def test_systematic_resample_is_deterministic_for_a_seed() -> None:
    weights = np.random.default_rng(5).dirichlet(np.ones(30))
    a = systematic_resample(weights, 50, rng=np.random.default_rng(42))
    b = systematic_resample(weights, 50, rng=np.random.default_rng(42))
    np.testing.assert_array_equal(a, b)
    others = [systematic_resample(weights, 50, rng=np.random.default_rng(s)) for s in range(10)]
    assert any(not np.array_equal(a, o) for o in others)


@pytest.mark.parametrize("hot", [0, 3, 6])
def test_systematic_resample_one_hot(hot: int) -> None:
    weights = np.zeros(7)
    weights[hot] = 1.0
    for seed in range(5):
        idx = systematic_resample(weights, 9, rng=np.random.default_rng(seed))
        np.testing.assert_array_equal(idx, np.full(9, hot))


def test_systematic_resample_accepts_unnormalised_weights() -> None:
    a = systematic_resample(np.array([1.0, 3.0]), 4, rng=np.random.default_rng(0))
    b = systematic_resample(np.array([0.25, 0.75]), 4, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(np.bincount(a, minlength=2), [1, 3])


@pytest.mark.parametrize("weights", [np.zeros(0), np.ones((2, 3)) / 6, np.float64(1.0)])
def test_systematic_resample_rejects_bad_shapes(weights) -> None:
    with pytest.raises(ValueError, match="non-empty 1-D"):
        systematic_resample(weights, 5, rng=np.random.default_rng(0))


class _AlmostOneGenerator:
    """A stand-in Generator whose single uniform draw is the largest double below 1."""

    def random(self) -> float:
        return float(np.nextafter(1.0, 0.0))


def test_systematic_resample_never_picks_a_zero_weight_particle_at_the_edge() -> None:
    weights = np.array([0.5, 0.5, 0.0])
    idx = systematic_resample(weights, 3, rng=_AlmostOneGenerator())
    assert weights[idx].min() > 0, idx


# ----------------------------------------------------------------------------- weights


def test_normalise_log_weights_is_max_subtracted_softmax() -> None:
    log_w = np.array([0.0, -1.0, -2.0, -np.inf])
    w, ok = normalise_log_weights(log_w)
    e = np.exp([0.0, -1.0, -2.0])
    assert ok
    np.testing.assert_allclose(w, [*(e / e.sum()), 0.0], rtol=1e-14)
    # Shifting every entry leaves the result unchanged.
    w2, _ = normalise_log_weights(log_w + 1234.5)
    np.testing.assert_allclose(w2, w, rtol=1e-12)


@pytest.mark.parametrize("shift", [1e5, -1e5, 700.0, -800.0, 1e300])
def test_normalise_log_weights_no_overflow_or_underflow(shift: float) -> None:
    with np.errstate(all="raise"):
        w, ok = normalise_log_weights(np.array([shift, shift, -np.inf, shift]))
    assert ok
    np.testing.assert_allclose(w, [1 / 3, 1 / 3, 0.0, 1 / 3], rtol=1e-14)


def test_normalise_log_weights_all_impossible_is_uniform_not_ok() -> None:
    w, ok = normalise_log_weights(np.full(4, -np.inf))
    assert not ok
    np.testing.assert_array_equal(w, np.full(4, 0.25))
    w, ok = normalise_log_weights(np.array([np.nan, -np.inf, np.nan]))
    assert not ok
    np.testing.assert_allclose(w, np.full(3, 1 / 3))


def test_normalise_log_weights_nan_entries_get_zero_weight() -> None:
    w, ok = normalise_log_weights(np.array([np.nan, -1.0, -1.0, np.nan]))
    assert ok
    np.testing.assert_array_equal(w, [0.0, 0.5, 0.5, 0.0])
    assert np.isfinite(w).all() and w.sum() == pytest.approx(1.0)


def test_normalise_log_weights_keeps_shape() -> None:
    w, ok = normalise_log_weights(np.zeros((2, 3)))
    assert ok and w.shape == (2, 3)
    np.testing.assert_allclose(w, 1 / 6)


def test_effective_sample_size() -> None:
    assert effective_sample_size(np.full(50, 1 / 50)) == pytest.approx(50.0)
    assert effective_sample_size(np.array([0.0, 1.0, 0.0])) == pytest.approx(1.0)
    assert effective_sample_size(np.array([0.5, 0.5, 0.0, 0.0])) == pytest.approx(2.0)
    assert effective_sample_size(np.array([0.7, 0.1, 0.1, 0.1])) == pytest.approx(1 / 0.52)


# ----------------------------------------------------------------------------- Eqn 11-12

#: Per-axis (a, b) of v_t = a v_{t-1} + b vF_t.
TRUE_COEFFICIENTS = np.array([[0.6, 0.5], [-0.3, 1.2], [0.9, 0.05]])


def known_motion(
    frames: int, coefficients: np.ndarray = TRUE_COEFFICIENTS, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Own and parent speeds ``(frames, 3)`` with ``v_s = a v_{s-1} + b vF_s`` exactly."""
    rng = np.random.default_rng(seed)
    parent = rng.normal(0.0, 8.0, (frames, 3)) + np.array([5.0, -3.0, 2.0])
    own = np.empty((frames, 3))
    own[0] = rng.normal(0.0, 8.0, 3)
    for s in range(1, frames):
        own[s] = coefficients[:, 0] * own[s - 1] + coefficients[:, 1] * parent[s]
    return own, parent


def test_eqn11_first_predictions() -> None:
    for kind in ("lsq", "ridge"):
        model = SpeedModel(kind)
        assert model.frames_seen == 0
        np.testing.assert_array_equal(model.predict([50.0, 0.0, 0.0]), np.zeros(3))
        model.update([1.0, -2.0, 3.0], [7.0, 7.0, 7.0])
        assert model.frames_seen == 1
        # Constant speed, whatever the parent does.
        np.testing.assert_array_equal(model.predict([-40.0, 9.0, 0.0]), [1.0, -2.0, 3.0])


def reference_predict(own, parent, parent_speed, kind, ridge=5.0, max_speed=np.inf):
    """Eqn 12 written axis by axis as the paper states it (the fit before it was batched)."""
    own, parent = np.array(own), np.array(parent)
    y, x_own, x_par = own[1:], own[:-1], parent[1:]
    mu = np.empty(3)
    for axis in range(3):
        X = np.stack([x_own[:, axis], x_par[:, axis]], axis=1)
        if kind == "lsq":
            c = np.linalg.lstsq(X, y[:, axis], rcond=None)[0]
        else:
            lam = ridge * max(1.0, float(np.mean(X * X)))
            A = X.T @ X + lam * np.eye(2)
            c = np.linalg.solve(A, X.T @ y[:, axis] + lam * np.array([0.0, 1.0]))
        mu[axis] = c[0] * own[-1, axis] + c[1] * parent_speed[axis]
    norm = float(np.linalg.norm(mu))
    if kind == "ridge" and norm > max_speed:
        mu = mu * (max_speed / norm)
    return mu


@settings(max_examples=200, deadline=None)
@given(
    history=arrays(
        np.float64,
        st.tuples(st.integers(2, 14), st.just(2), st.just(3)),
        elements=st.floats(-80, 80, allow_nan=False),
    ),
    parent_speed=arrays(np.float64, (3,), elements=st.floats(-80, 80, allow_nan=False)),
    kind=st.sampled_from(["lsq", "ridge"]),
    window=st.integers(2, 12),
)
def test_predict_is_bit_identical_to_the_axis_by_axis_fit(history, parent_speed, kind, window):
    model = SpeedModel(kind, window=window, max_speed=60.0)
    for own, parent in history:
        model.update(own, parent)
    kept = history[-(window + 1) :]
    # Hypothesis finds near-singular windows (speeds like 1e-300 mm) whose least-squares
    # speed overflows np.linalg.norm in the reference, or is inf * 0 = NaN in both; the two
    # must agree there too, and numpy's warnings about it are expected.
    with np.errstate(over="ignore", invalid="ignore"):
        want = reference_predict(kept[:, 0], kept[:, 1], parent_speed, kind, max_speed=60.0)
        got = model.predict(parent_speed)
    np.testing.assert_array_equal(got, want)


def test_lsq_recovers_known_coefficients_and_predicts_exactly() -> None:
    own, parent = known_motion(9)
    model = SpeedModel("lsq", window=10)
    for s in range(8):
        model.update(own[s], parent[s])
    mu = model.predict(parent[8])
    np.testing.assert_allclose(model.coefficients, TRUE_COEFFICIENTS, atol=1e-10)
    np.testing.assert_allclose(mu, own[8], atol=1e-9)


def test_lsq_with_two_samples_interpolates_them_exactly() -> None:
    # Three frames give two pairs (v_{s-1}, vF_s) -> v_s per axis: a square system.
    own, parent = known_motion(4, seed=3)
    model = SpeedModel("lsq")
    for s in range(3):
        model.update(own[s], parent[s])
    np.testing.assert_allclose(model.predict(parent[3]), own[3], atol=1e-9)
    np.testing.assert_allclose(model.coefficients, TRUE_COEFFICIENTS, atol=1e-9)


def test_lsq_with_one_sample_is_the_minimum_norm_solution() -> None:
    model = SpeedModel("lsq")
    model.update([2.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    model.update([5.0, 0.0, 0.0], [4.0, 0.0, 0.0])
    mu = model.predict([1.0, 0.0, 0.0])
    # x = (2, 4), y = 5: c = x y / |x|^2 = (0.5, 1.0)
    np.testing.assert_allclose(model.coefficients[0], [0.5, 1.0], atol=1e-12)
    assert mu[0] == pytest.approx(0.5 * 5.0 + 1.0 * 1.0)
    np.testing.assert_allclose(mu[1:], 0.0, atol=1e-12)


def test_ridge_zero_is_least_squares_capped_even_when_singular() -> None:
    """--ridge 0 (allowed: ">= 0") is plain least squares: the one-sample window, whose
    normal equations are singular, gives the minimum-norm fit, then the cap."""
    plain, ridge0 = SpeedModel("lsq"), SpeedModel("ridge", ridge=0.0, max_speed=3.0)
    for model in (plain, ridge0):
        model.update([2.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        model.update([5.0, 0.0, 0.0], [4.0, 0.0, 0.0])
    mu_plain, mu = plain.predict([1.0, 0.0, 0.0]), ridge0.predict([1.0, 0.0, 0.0])
    np.testing.assert_array_equal(ridge0.coefficients, plain.coefficients)
    assert mu_plain[0] == pytest.approx(3.5) and mu[0] == pytest.approx(3.0)  # capped


def test_ridge_is_exact_for_the_prior_motion() -> None:
    # The child moves with its parent: c = (0, 1) is the prior and the exact fit.
    rng = np.random.default_rng(7)
    parent = rng.normal(0.0, 10.0, (6, 3))
    model = SpeedModel("ridge", max_speed=1e9)
    for s in range(5):
        model.update(parent[s], parent[s])
    mu = model.predict(parent[5])
    np.testing.assert_allclose(model.coefficients, np.tile([0.0, 1.0], (3, 1)), atol=1e-12)
    np.testing.assert_allclose(mu, parent[5], atol=1e-12)


def test_few_noisy_samples_lsq_explodes_ridge_stays_bounded() -> None:
    # Three frames (two pairs per axis) of a child moving at about its parent's speed, with
    # ~0.5 mm/frame of noise; then the parent speeds up from 10 to 30 mm/frame per axis.
    own = np.array([[10.0, 10.0, 10.0], [10.5, 9.6, 10.2], [9.8, 10.3, 10.1]])
    parent = np.array([[10.0, 10.0, 10.0], [10.0, 10.0, 10.0], [10.1, 9.9, 10.05]])
    next_parent = np.array([30.0, 30.0, 30.0])
    lsq = SpeedModel("lsq")
    ridge = SpeedModel("ridge", max_speed=60.0)
    for s in range(3):
        lsq.update(own[s], parent[s])
        ridge.update(own[s], parent[s])
    mu_lsq = lsq.predict(next_parent)
    mu_ridge = ridge.predict(next_parent)
    # lsq interpolates the noise. For x it solves 10 a + 10 b = 10.5, 10.5 a + 10.1 b = 9.8:
    np.testing.assert_allclose(lsq.coefficients[0], [-2.0125, 3.0625], rtol=1e-9)
    X = np.array([[own[0, 0], parent[1, 0]], [own[1, 0], parent[2, 0]]])
    np.testing.assert_allclose(lsq.coefficients[0], np.linalg.solve(X, own[1:, 0]), rtol=1e-9)
    assert mu_lsq[0] == pytest.approx(-2.0125 * 9.8 + 3.0625 * 30.0)
    # Observed: |coefficients| up to 3.6 and a child speed of about 120 mm/frame (2.3 times
    # the parent's 52) instead of moving with the parent.
    assert np.abs(lsq.coefficients).max() > 3.5
    assert np.linalg.norm(mu_lsq) > 2.0 * np.linalg.norm(next_parent)
    assert np.linalg.norm(mu_lsq) > 60.0
    # ridge stays near "moves with the parent" (c = (0, 1)) and under max_speed.
    assert np.abs(ridge.coefficients).max() <= 1.5
    np.testing.assert_allclose(ridge.coefficients, np.tile([0.0, 1.0], (3, 1)), atol=0.01)
    np.testing.assert_allclose(mu_ridge, next_parent, atol=0.5)
    assert np.linalg.norm(mu_ridge) <= 60.0


def test_few_noisy_samples_sweep() -> None:
    """1-3 noisy pairs of a smooth motion, 200 seeds: what each fit does (observed values)."""
    lsq_c, ridge_c, lsq_mu, ridge_mu = [], [], [], []
    for seed in range(200):
        rng = np.random.default_rng(seed)
        for updates in (2, 3, 4):
            parent = rng.normal(0, 10, (updates + 1, 3)) + np.array([10.0, 0.0, -5.0])
            own = np.zeros((updates + 1, 3))
            own[0] = rng.normal(0, 10, 3)
            for s in range(1, updates + 1):
                own[s] = 0.5 * own[s - 1] + 0.8 * parent[s]
            own += rng.normal(0, 3, own.shape)
            lsq, ridge = SpeedModel("lsq"), SpeedModel("ridge", max_speed=60.0)
            for s in range(updates):
                lsq.update(own[s], parent[s])
                ridge.update(own[s], parent[s])
            lsq_mu.append(np.linalg.norm(lsq.predict(parent[updates])))
            ridge_mu.append(np.linalg.norm(ridge.predict(parent[updates])))
            lsq_c.append(np.abs(lsq.coefficients).max())
            ridge_c.append(np.abs(ridge.coefficients).max())
    lsq_c, ridge_c = np.array(lsq_c), np.array(ridge_c)
    lsq_mu, ridge_mu = np.array(lsq_mu), np.array(ridge_mu)
    # Observed for lsq: coefficients up to ~220 (two pairs: the exact solve of a near-singular
    # 2x2 system), predicted speeds up to ~4200 mm/frame, ~5% of them above 60 mm/frame.
    assert lsq_c.max() > 100.0
    assert lsq_mu.max() > 1000.0
    assert np.mean(lsq_mu > 60.0) > 0.02
    # Observed for ridge: the 99th percentile of |c| is ~1.23, the largest ~1.67 (one pair
    # whose own speed differs a lot from its parent's); speeds stay under max_speed.
    assert np.quantile(ridge_c, 0.99) <= 1.5
    assert ridge_c.max() <= 2.0
    assert ridge_mu.max() <= 60.0


def test_ridge_caps_constant_speed_prediction_but_lsq_does_not() -> None:
    ridge, lsq = SpeedModel("ridge", max_speed=10.0), SpeedModel("lsq", max_speed=10.0)
    for model in (ridge, lsq):
        model.update([30.0, 40.0, 0.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(ridge.predict(np.zeros(3)), [6.0, 8.0, 0.0])
    np.testing.assert_allclose(lsq.predict(np.zeros(3)), [30.0, 40.0, 0.0])


@pytest.mark.parametrize("window", [2, 3, 5])
def test_window_keeps_only_the_last_window_pairs(window: int) -> None:
    # Old frames follow another law; the last `window` pairs follow TRUE_COEFFICIENTS.
    old = np.array([[-0.8, 2.0], [1.5, -0.7], [0.2, 0.3]])
    rng = np.random.default_rng(window)
    frames = 12 + window
    parent = rng.normal(0.0, 8.0, (frames + 1, 3)) + 3.0
    own = np.empty((frames + 1, 3))
    own[0] = rng.normal(0.0, 8.0, 3)
    switch = frames - window  # pairs s > switch follow the new law
    for s in range(1, frames + 1):
        c = old if s <= switch else TRUE_COEFFICIENTS
        own[s] = c[:, 0] * own[s - 1] + c[:, 1] * parent[s]
    model = SpeedModel("lsq", window=window)
    for s in range(frames + 1):
        model.update(own[s], parent[s])
        assert model.frames_seen == min(s + 1, window + 1)
    model.predict(parent[0])
    np.testing.assert_allclose(model.coefficients, TRUE_COEFFICIENTS, atol=1e-8)
    # One more old pair in the fit would spoil it: the same data with a wider window does not
    # recover the coefficients.
    wider = SpeedModel("lsq", window=window + 1)
    for s in range(frames + 1):
        wider.update(own[s], parent[s])
    wider.predict(parent[0])
    assert np.abs(wider.coefficients - TRUE_COEFFICIENTS).max() > 1e-3


def test_update_copies_its_inputs() -> None:
    own = np.array([1.0, 2.0, 3.0])
    model = SpeedModel("lsq")
    model.update(own, np.zeros(3))
    own[:] = 99.0
    np.testing.assert_array_equal(model.predict(np.zeros(3)), [1.0, 2.0, 3.0])


@pytest.mark.parametrize("kwargs", [{"kind": "kalman"}, {"window": 1}, {"window": 0}])
def test_speed_model_rejects_bad_arguments(kwargs) -> None:
    with pytest.raises(ValueError):
        SpeedModel(**kwargs)


def test_true_coefficients_are_not_degenerate() -> None:
    # Guard for the tests above: the generated regressors have full rank per axis.
    own, parent = known_motion(9)
    for axis in range(3):
        X = np.stack([own[:-1, axis], parent[1:, axis]], axis=1)
        assert np.linalg.cond(X) < 1e3
    assert math.isfinite(float(np.abs(own).max()))
