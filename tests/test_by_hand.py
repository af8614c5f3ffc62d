"""Tracker maths checked against numbers solved by hand.

Every expected value below is a literal or a short closed form derived in the test's docstring
or comments, never computed by calling the code under test. Fixtures are tiny (a few speeds,
a 5x8 image, a three-frame event stream) so that each number can be checked on paper.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jcmm_viz.events import FrameEvent
from jcmm_viz.likelihood import (
    HAVE_NUMBA,
    LIMB_MIX,
    LOG_ODDS_CLIP,
    AppearanceModel,
    ColourBinner,
    _log_odds,
    _smoothed,
    bhattacharyya,
    rect_corners,
    rect_histograms,
)
from jcmm_viz.metrics import LOST_THRESHOLD_MM, MetricsCollector
from jcmm_viz.motion import (
    SpeedModel,
    effective_sample_size,
    normalise_log_weights,
    sphere_push,
    systematic_resample,
)

BACKENDS = [
    "numpy",
    pytest.param("numba", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="no numba")),
]


# ============================================================================ motion.py
# ----------------------------------------------------------------------- Eqn 11


@pytest.mark.parametrize("kind", ["lsq", "ridge"])
def test_eqn11_t1_is_zero_and_t2_is_the_last_own_speed(kind: str) -> None:
    """t = 1: no speed recorded yet, mu = v_0 = 0. t = 2: one speed v_1 recorded, mu = v_1
    (constant speed), whatever the parent does."""
    model = SpeedModel(kind)
    assert model.frames_seen == 0
    np.testing.assert_array_equal(model.predict([7.0, 8.0, 9.0]), [0.0, 0.0, 0.0])
    model.update([3.0, -4.0, 12.0], [100.0, 100.0, 100.0])
    assert model.frames_seen == 1
    np.testing.assert_array_equal(model.predict([-50.0, 0.0, 50.0]), [3.0, -4.0, 12.0])


def test_eqn11_t2_ridge_caps_the_constant_speed() -> None:
    """v_1 = (3, -4, 12), |v_1| = 13. With max_speed 5 the ridge model scales it by 5/13:
    (15/13, -20/13, 60/13). lsq has no cap (max_speed is a ridge option)."""
    ridge = SpeedModel("ridge", max_speed=5.0)
    lsq = SpeedModel("lsq", max_speed=5.0)
    for model in (ridge, lsq):
        model.update([3.0, -4.0, 12.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(ridge.predict([0.0, 0.0, 0.0]), [15 / 13, -20 / 13, 60 / 13])
    np.testing.assert_array_equal(lsq.predict([0.0, 0.0, 0.0]), [3.0, -4.0, 12.0])


# ----------------------------------------------------------------------- Eqn 12, lsq

# Per axis, own speeds v_1..v_4 and parent speeds p_1..p_4 (p_1 is never used: the pairs are
# (v_{s-1}, p_s) -> v_s for s = 2..4).
#   axis x, c = (0.5, 2):  v = 4, 4, 2, 3   p = -, 1, 0, 1
#       v_2 = 0.5*4 + 2*1 = 4,  v_3 = 0.5*4 + 2*0 = 2,  v_4 = 0.5*2 + 2*1 = 3
#   axis y: the x axis times -1 (still c = (0.5, 2)).
#   axis z, c = (1, -1):   v = 4, 3, 3, 2   p = -, 1, 0, 1
#       v_2 = 4 - 1 = 3,  v_3 = 3 - 0 = 3,  v_4 = 3 - 1 = 2
# The rows (4, 1), (4, 0), (2, 1) have rank 2, so the fit is exact and unique.
# Next frame's parent speed p_5 = (2, -2, 2):
#   mu_x = 0.5*3 + 2*2 = 5.5,  mu_y = -5.5,  mu_z = 1*2 + (-1)*2 = 0.
_OWN = [[4.0, -4.0, 4.0], [4.0, -4.0, 3.0], [2.0, -2.0, 3.0], [3.0, -3.0, 2.0]]
_PARENT = [[9.0, 9.0, 9.0], [1.0, -1.0, 1.0], [0.0, 0.0, 0.0], [1.0, -1.0, 1.0]]


def test_eqn12_lsq_exact_fit_three_pairs() -> None:
    """See the table above: c = (0.5, 2), (0.5, 2), (1, -1); mu = (5.5, -5.5, 0)."""
    model = SpeedModel("lsq")
    for own, parent in zip(_OWN, _PARENT, strict=True):
        model.update(own, parent)
    mu = model.predict([2.0, -2.0, 2.0])
    np.testing.assert_allclose(model.coefficients, [[0.5, 2.0], [0.5, 2.0], [1.0, -1.0]])
    np.testing.assert_allclose(mu, [5.5, -5.5, 0.0], atol=1e-12)


def test_eqn12_lsq_one_pair_is_the_minimum_norm_solution() -> None:
    """t = 3: one pair per axis, two unknowns. Minimum norm: c = x y / |x|^2.

    v_1 = (1, 2, 0), v_2 = (1, 4, 0), p_2 = (0, 2, 0): the pairs x = (v_1, p_2), y = v_2 are
      axis x: x = (1, 0), y = 1 -> c = (1, 0)
      axis y: x = (2, 2), y = 4 -> c = (2, 2) * 4 / 8 = (1, 1)
      axis z: x = (0, 0), y = 0 -> c = (0, 0) (the pseudo-inverse of 0 is 0)
    With p_3 = (3, 3, 6): mu = (1*1 + 0*3, 1*4 + 1*3, 0) = (1, 7, 0).
    """
    model = SpeedModel("lsq")
    model.update([1.0, 2.0, 0.0], [5.0, 5.0, 5.0])
    model.update([1.0, 4.0, 0.0], [0.0, 2.0, 0.0])
    mu = model.predict([3.0, 3.0, 6.0])
    np.testing.assert_allclose(model.coefficients, [[1.0, 0.0], [1.0, 1.0], [0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(mu, [1.0, 7.0, 0.0], atol=1e-12)


def test_eqn12_lsq_uses_only_the_last_window_pairs() -> None:
    """window = 2 keeps the last 3 own speeds, i.e. 2 pairs. Every axis the same scalars:

      v = 100, -50, 4, 4, 2     p = 0, 7, 0, 1, 0
      kept: v_3..v_5 = 4, 4, 2 and p_4, p_5 = 1, 0 -> pairs (4, 1) -> 4 and (4, 0) -> 2
      solved: 4 c0 = 2 -> c0 = 0.5;  4*0.5 + c1 = 4 -> c1 = 2
    With p_6 = 2: mu = 0.5*2 + 2*2 = 5. The dropped pairs ((100, 7) -> -50, (-50, 0) -> 4)
    are far from c = (0.5, 2): a window of 4 (all of them) gives another fit.
    """
    own = [100.0, -50.0, 4.0, 4.0, 2.0]
    parent = [0.0, 7.0, 0.0, 1.0, 0.0]
    short = SpeedModel("lsq", window=2)
    full = SpeedModel("lsq", window=4)
    for v, p in zip(own, parent, strict=True):
        short.update([v] * 3, [p] * 3)
        full.update([v] * 3, [p] * 3)
    assert short.frames_seen == 3 and full.frames_seen == 5
    np.testing.assert_allclose(short.predict([2.0] * 3), [5.0] * 3)
    np.testing.assert_allclose(short.coefficients, [[0.5, 2.0]] * 3)
    full.predict([2.0] * 3)
    assert not np.allclose(full.coefficients, [[0.5, 2.0]] * 3, atol=0.05)


# ----------------------------------------------------------------------- Eqn 12, ridge


def test_eqn12_ridge_normal_equations_by_hand() -> None:
    """One pair per axis (the t = 3 case), ridge = 1, so lam = max(1, mean(X^2)) and
    c = (X'X + lam I)^-1 (X'y + lam (0, 1)).

    v_1 = (1, 2, 0), v_2 = (1, 4, 0), p_2 = (0, 2, 0) (same pairs as the min-norm test):
      axis x: X = [1 0], y = 1, mean(X^2) = 1/2 -> lam = 1.
              A = [[2, 0], [0, 1]], b = (1, 0) + (0, 1) = (1, 1) -> c = (1/2, 1)
      axis y: X = [2 2], y = 4, mean(X^2) = 4 -> lam = 4.
              A = [[8, 4], [4, 8]], b = (8, 8) + (0, 4) = (8, 12), det 48,
              c = [[8, -4], [-4, 8]] (8, 12) / 48 = (16, 64) / 48 = (1/3, 4/3)
      axis z: X = [0 0], y = 0 -> lam = 1, A = I, b = (0, 1) -> c = (0, 1), the prior.
    lsq gave (1, 0), (1, 1), (0, 0) on the same data: ridge is pulled towards (0, 1).
    With p_3 = (3, 3, 6) and last = v_2 = (1, 4, 0):
      mu = (1/2 + 3, 4/3 + 4, 6) = (7/2, 16/3, 6),  |mu|^2 = 49/4 + 256/9 + 36 = 2761/36.
    """
    model = SpeedModel("ridge", ridge=1.0)
    model.update([1.0, 2.0, 0.0], [5.0, 5.0, 5.0])
    model.update([1.0, 4.0, 0.0], [0.0, 2.0, 0.0])
    mu = model.predict([3.0, 3.0, 6.0])
    np.testing.assert_allclose(
        model.coefficients, [[0.5, 1.0], [1 / 3, 4 / 3], [0.0, 1.0]], atol=1e-12
    )
    np.testing.assert_allclose(mu, [3.5, 16 / 3, 6.0], atol=1e-12)


def test_eqn12_ridge_max_speed_caps_the_norm() -> None:
    """The same data with max_speed = 5: mu = (7/2, 16/3, 6) scaled by 5 / (sqrt(2761)/6)."""
    model = SpeedModel("ridge", ridge=1.0, max_speed=5.0)
    model.update([1.0, 2.0, 0.0], [5.0, 5.0, 5.0])
    model.update([1.0, 4.0, 0.0], [0.0, 2.0, 0.0])
    mu = model.predict([3.0, 3.0, 6.0])
    scale = 5.0 * 6.0 / math.sqrt(2761.0)
    np.testing.assert_allclose(mu, [3.5 * scale, 16 / 3 * scale, 6.0 * scale], atol=1e-12)
    assert math.hypot(*mu) == pytest.approx(5.0)
    # Under the cap nothing changes: max_speed = 9 > sqrt(2761)/6 = 8.757...
    uncapped = SpeedModel("ridge", ridge=1.0, max_speed=9.0)
    uncapped.update([1.0, 2.0, 0.0], [5.0, 5.0, 5.0])
    uncapped.update([1.0, 4.0, 0.0], [0.0, 2.0, 0.0])
    np.testing.assert_allclose(uncapped.predict([3.0, 3.0, 6.0]), [3.5, 16 / 3, 6.0])


# ----------------------------------------------------------------------- Eqn 10


def test_sphere_push_exact_radius_outside_and_inside() -> None:
    """(3, 4, 0) is 5 from 0: radius 10 doubles it, (6, 8, 0). (0, 0, -2) lies inside a
    radius-5 sphere: pushed out along -z to (0, 0, -5). Around (1, 1, 1), (1, 4, 5) is
    (0, 3, 4) away: radius 10 -> (1, 7, 9)."""
    np.testing.assert_allclose(sphere_push([[3.0, 4.0, 0.0]], np.zeros(3), 10.0), [[6, 8, 0]])
    np.testing.assert_allclose(sphere_push([[0.0, 0.0, -2.0]], np.zeros(3), 5.0), [[0, 0, -5]])
    np.testing.assert_allclose(
        sphere_push([[1.0, 4.0, 5.0]], np.array([1.0, 1.0, 1.0]), 10.0), [[1.0, 7.0, 9.0]]
    )


class _FixedNormal:
    """An rng stand-in: standard_normal returns a chosen array (and records the shape)."""

    def __init__(self, values: np.ndarray):
        self.values = np.asarray(values, dtype=np.float64)
        self.shapes: list[tuple[int, ...]] = []

    def standard_normal(self, shape):
        self.shapes.append(tuple(shape))
        return self.values.reshape(shape)


def test_sphere_push_point_at_the_centre() -> None:
    """No direction: without rng it goes to +x, centre + (R, 0, 0); with rng the direction is
    one standard_normal draw of shape (degenerate count, 3): the draw (0, 3, 4) normalised,
    times R = 10 -> (0, 6, 8) from the centre. A regular point beside it is unaffected."""
    centre = np.array([10.0, 20.0, 30.0])
    points = np.array([[10.0, 20.0, 30.0], [10.0, 20.0, 35.0]])
    np.testing.assert_allclose(sphere_push(points, centre, 10.0), [[20, 20, 30], [10, 20, 40]])
    rng = _FixedNormal([[0.0, 3.0, 4.0]])
    np.testing.assert_allclose(
        sphere_push(points, centre, 10.0, rng=rng), [[10, 26, 38], [10, 20, 40]]
    )
    assert rng.shapes == [(1, 3)]
    # A real generator: the direction is random, the radius exact.
    out = sphere_push(points[:1], centre, 10.0, rng=np.random.default_rng(0))
    assert np.linalg.norm(out[0] - centre) == pytest.approx(10.0)


def test_sphere_push_broadcasts_centres() -> None:
    """Points (2, 2, 3) against centres (2, 1, 3): each group around its own centre, R = 10.
    Group 0 around 0: (2, 0, 0) -> (10, 0, 0); (0, 0, -7) -> (0, 0, -10).
    Group 1 around (100, 0, 0): offsets (0, 5, 0) -> (0, 10, 0); (3, 4, 0) -> (6, 8, 0)."""
    points = np.array([[[2.0, 0, 0], [0, 0, -7.0]], [[100.0, 5, 0], [103.0, 4, 0]]])
    centres = np.array([[[0.0, 0, 0]], [[100.0, 0, 0]]])
    np.testing.assert_allclose(
        sphere_push(points, centres, 10.0),
        [[[10, 0, 0], [0, 0, -10]], [[100, 10, 0], [106, 8, 0]]],
    )
    # Points each sitting on their own centre (N, 3) vs (N, 3): both go to +x.
    np.testing.assert_allclose(
        sphere_push(centres[:, 0], centres[:, 0], 2.0), [[2.0, 0, 0], [102.0, 0, 0]]
    )


# ----------------------------------------------------------------------- weights


@pytest.mark.parametrize(
    ("weights", "ess"),
    [
        ([0.5, 0.5], 2.0),  # 1 / (1/4 + 1/4)
        ([1.0, 0.0, 0.0], 1.0),  # 1 / 1
        ([0.25] * 4, 4.0),  # 1 / (4 / 16)
        ([0.7, 0.2, 0.1], 1 / 0.54),  # 1 / (0.49 + 0.04 + 0.01)
    ],
)
def test_effective_sample_size(weights, ess: float) -> None:
    assert effective_sample_size(np.array(weights)) == pytest.approx(ess, rel=1e-12)


class _FixedUniform:
    """An rng stand-in whose random() returns u (and counts the calls)."""

    def __init__(self, u: float):
        self.u = u
        self.calls = 0

    def random(self) -> float:
        self.calls += 1
        return self.u


@pytest.mark.parametrize(
    ("u", "expected"),
    [
        # cumulative (0.1, 0.7, 1.0); positions (u + k) / 5, index = first cumulative > pos
        (0.0, [0, 1, 1, 1, 2]),  # 0, .2, .4, .6, .8
        (0.25, [0, 1, 1, 1, 2]),  # .05, .25, .45, .65, .85
        (0.9, [1, 1, 1, 2, 2]),  # .18, .38, .58, .78, .98: particle 0 (m w = 0.5) not drawn
    ],
)
def test_systematic_resample_fixed_uniform(u: float, expected: list[int]) -> None:
    """weights (0.1, 0.6, 0.3), m = 5: each index appears floor(m w_i) or ceil(m w_i) times
    (m w = 0.5, 3, 1.5). The weights may be unnormalised: (1, 6, 3) gives the same."""
    rng = _FixedUniform(u)
    assert systematic_resample(np.array([0.1, 0.6, 0.3]), 5, rng=rng).tolist() == expected
    assert rng.calls == 1  # one uniform draw for all m positions
    assert systematic_resample(np.array([1.0, 6.0, 3.0]), 5, rng=_FixedUniform(u)).tolist() == (
        expected
    )


def test_systematic_resample_zero_weight_tail_guard() -> None:
    """weights (0.5, 0.5, 0), m = 3, u = the largest float below 1 (what random() can return).
    Positions: u/3 = 0.333 -> 0; (u + 1)/3: u + 1 rounds to 2.0, 2/3 -> 1; (u + 2)/3: u + 2
    rounds to 3.0, 3/3 = 1.0 exactly, and the first cumulative (0.5, 1, 1) above 1.0 is past
    the end (index 3). The guard sends it to the last particle with weight, 1, never to the
    zero-weight particle 2 (nor out of range)."""
    u = float(np.nextafter(1.0, 0.0))
    idx = systematic_resample(np.array([0.5, 0.5, 0.0]), 3, rng=_FixedUniform(u))
    assert idx.tolist() == [0, 1, 1]
    # u = 1.0 itself (outside random()'s range, the same guard): positions .25, .5, .75, 1.
    idx = systematic_resample(np.array([0.25, 0.75, 0.0, 0.0]), 4, rng=_FixedUniform(1.0))
    assert idx.tolist() == [1, 1, 1, 1]


def test_normalise_log_weights_by_hand() -> None:
    """(log 1, log 3) -> (1, 3) / 4. Shifted by 1000 (exp would overflow without the max
    subtraction): the same. All -inf: uniform 1/3, ok False. NaN counts as impossible:
    (NaN, log 1, log 3) -> (0, 1/4, 3/4); all NaN, or -inf and NaN only: uniform, ok False."""
    w, ok = normalise_log_weights(np.log([1.0, 3.0]))
    np.testing.assert_allclose(w, [0.25, 0.75])
    assert ok is True
    w, ok = normalise_log_weights(1000.0 + np.log([1.0, 3.0]))
    np.testing.assert_allclose(w, [0.25, 0.75])
    w, ok = normalise_log_weights(np.full(3, -np.inf))
    np.testing.assert_array_equal(w, [1 / 3] * 3)
    assert ok is False
    w, ok = normalise_log_weights(np.array([np.nan, 0.0, math.log(3.0)]))
    np.testing.assert_allclose(w, [0.0, 0.25, 0.75])
    assert ok is True
    for bad in ([np.nan, np.nan], [-np.inf, np.nan]):
        w, ok = normalise_log_weights(np.array(bad))
        np.testing.assert_array_equal(w, [0.5, 0.5])
        assert ok is False


# ============================================================================ metrics.py

_NAN3 = [np.nan, np.nan, np.nan]


def _event(frame: int, errors, px_errors, *, known=True) -> FrameEvent:
    """A FrameEvent for 2 joints whose estimate - ground truth is ``errors`` (K, 3) and whose
    pixel offset is ``px_errors`` (K, 2); NaN rows make that joint's truth unknown."""
    truth = np.array([[100.0, 2000.0, 1000.0], [300.0, 2000.0, 900.0]])
    truth_px = np.array([[320.0, 240.0], [330.0, 260.0]])
    errors = np.array(errors, dtype=np.float64)
    px_errors = np.array(px_errors, dtype=np.float64)
    estimate = np.where(np.isnan(errors), truth, truth + errors)
    estimate_px = np.where(np.isnan(px_errors), truth_px, truth_px + px_errors)
    gt = np.where(np.isnan(errors), np.nan, truth)
    gt_px = np.where(np.isnan(px_errors), np.nan, truth_px)
    return FrameEvent(
        frame=frame,
        time=frame / 25.0,
        joints=(),
        estimate=estimate,
        estimate_px=estimate_px,
        ground_truth=gt if known else None,
        ground_truth_px=gt_px if known else None,
    )


def _stream() -> list[FrameEvent]:
    """Frame 0: the start frame, a huge error that skip_first must drop.
    Frame 1: a (3, -4, 0) |5| px (3, 4) |5|;    b (0, 0, 100) |100| (exactly the threshold), px 0.
    Frame 2: no ground truth at all (skipped).
    Frame 3: a (-6, 8, 0) |10| px (6, -8) |10|; b (0, -120, 160) |200| (lost), px (-3, 4) |5|.
    Frame 4: a unknown (NaN);                 b (30, 40, 0) |50|, px (8, 6) |10|.
    """
    return [
        _event(0, [[1000.0, 0, 0], [0, 0, 1000.0]], [[50.0, 0], [0, 50.0]]),
        _event(1, [[3.0, -4, 0], [0, 0, 100.0]], [[3.0, 4], [0, 0.0]]),
        _event(2, [[1.0, 1, 1], [1, 1, 1.0]], [[1.0, 1], [1, 1.0]], known=False),
        _event(3, [[-6.0, 8, 0], [0, -120, 160.0]], [[6.0, -8], [-3, 4.0]]),
        _event(4, [_NAN3, [30.0, 40, 0]], [[np.nan, np.nan], [8.0, 6]]),
    ]


def test_metrics_by_hand() -> None:
    """Joint a, frames 1 and 3: |e| = (3, 4, 0), (6, 8, 0).
      Mean (Eqn 14, absolute) = (4.5, 6, 0) (the signed mean would be (-1.5, 2, 0)).
      Std (Eqn 15, about that mean, / T) = (1.5, 2, 0). 3D: 5, 10 -> mean 7.5, max 10.
      px: 5, 10 -> 7.5. lost 0/2.
    Joint b, frames 1, 3, 4: |e| = (0, 0, 100), (0, 120, 160), (30, 40, 0).
      Mean = (10, 160/3, 260/3).
      Std x: 0, 0, 30 about 10 -> sqrt((100 + 100 + 400)/3) = sqrt(200) = 10 sqrt 2.
      Std y: 0, 120, 40 about 160/3 -> devs (-160, 200, -40)/3, squares sum 67200/9,
             /3 = 22400/9 -> 40 sqrt(14) / 3.
      Std z: 100, 160, 0 about 260/3 -> devs (40, 220, -260)/3, squares sum 117600/9,
             /3 = 39200/9 -> 140 sqrt(2) / 3.
      3D: 100, 200, 50 -> mean 350/3, max 200. px: 0, 5, 10 -> 5.
      lost: 100 is not over LOST_THRESHOLD_MM (100), 200 is -> 1/3.
    """
    assert LOST_THRESHOLD_MM == 100.0
    metrics = MetricsCollector(("a", "b"))
    for event in _stream():
        metrics(event)
    assert metrics.frames == [1, 3, 4]
    np.testing.assert_allclose(
        metrics.per_frame_3d(), [[5.0, 100.0], [10.0, 200.0], [np.nan, 50.0]]
    )
    summary = metrics.summary()
    a, b = summary["a"], summary["b"]
    np.testing.assert_allclose(a.mean, [4.5, 6.0, 0.0])
    np.testing.assert_allclose(a.std, [1.5, 2.0, 0.0], atol=1e-12)
    assert (a.mean_3d, a.max_3d, a.mean_px) == pytest.approx((7.5, 10.0, 7.5))
    assert a.lost_fraction == 0.0 and a.frames == 2
    np.testing.assert_allclose(b.mean, [10.0, 160 / 3, 260 / 3])
    np.testing.assert_allclose(
        b.std, [10 * math.sqrt(2), 40 * math.sqrt(14) / 3, 140 * math.sqrt(2) / 3]
    )
    assert (b.mean_3d, b.max_3d, b.mean_px) == pytest.approx((350 / 3, 200.0, 5.0))
    assert b.lost_fraction == pytest.approx(1 / 3) and b.frames == 3


def test_metrics_without_skip_first_counts_the_start_frame() -> None:
    """skip_first=False: frame 0 counts too. Joint a: 3D 1000, 5, 10 -> mean 1015/3, max
    1000, lost 1/3; px 50, 5, 10 -> 65/3. Mean x: (1000 + 3 + 6)/3 = 1009/3."""
    metrics = MetricsCollector(("a", "b"), skip_first=False)
    for event in _stream():
        metrics(event)
    assert metrics.frames == [0, 1, 3, 4]
    a = metrics.summary()["a"]
    assert (a.mean_3d, a.max_3d, a.mean_px) == pytest.approx((1015 / 3, 1000.0, 65 / 3))
    assert a.mean[0] == pytest.approx(1009 / 3)
    assert a.lost_fraction == pytest.approx(1 / 3) and a.frames == 3


def test_metrics_skip_the_first_event_seen_and_unknown_joints() -> None:
    """skip_first drops the first event *seen* (a run started at frame 3 has frame 3 as its
    given start), so only frame 4 counts: joint a, unknown there, has no entry; b's 50 mm is
    over a custom threshold of 40 mm -> lost 1/1."""
    events = _stream()
    metrics = MetricsCollector(("a", "b"), lost_threshold=40.0)
    for event in events[3:]:
        metrics(event)
    assert metrics.frames == [4]
    summary = metrics.summary()
    assert set(summary) == {"b"}
    assert summary["b"].mean_3d == pytest.approx(50.0) and summary["b"].lost_fraction == 1.0


# ============================================================================ likelihood.py

# A 5 x 8 bin image: bins[y, x] = 8 y + x, so each pixel has its own bin (40 bins) and a
# histogram lists exactly which pixel centres were covered, with which weight.
_IDS = (8 * np.arange(5)[:, None] + np.arange(8)[None, :]).astype(np.int32)


def _hist_of(weights: dict[tuple[int, int], float], n_bins: int = 40) -> np.ndarray:
    out = np.zeros(n_bins)
    for (x, y), w in weights.items():
        out[8 * y + x] += w
    return out


@pytest.mark.parametrize("backend", BACKENDS)
def test_rect_histograms_axis_aligned_by_hand(backend: str) -> None:
    """a = (1, 2), b = (5, 2), height 3: d = (1, 0), n = (0, 1), L = 4, h = 1.5.
    Inside: s = x - 1 in [0, 4] -> x = 1..5 (both ends included); |q| = |y - 2| <= 1.5 ->
    y = 1, 2, 3. k = 1 - (q/h)^2: 1 on row 2, 1 - (1/1.5)^2 = 5/9 on rows 1 and 3.
    Reversed (b -> a) the normal flips, k is even in q: the same pixels and weights."""
    expected = {(x, 2): 1.0 for x in range(1, 6)}
    expected |= {(x, y): 5 / 9 for x in range(1, 6) for y in (1, 3)}
    a, b = np.array([[1.0, 2.0]]), np.array([[5.0, 2.0]])
    hist = rect_histograms(_IDS, 40, a, b, 3.0, backend=backend)
    np.testing.assert_allclose(hist[0], _hist_of(expected), atol=1e-12)
    assert hist.sum() == pytest.approx(5 + 10 * 5 / 9)
    back = rect_histograms(_IDS, 40, b, a, 3.0, backend=backend)
    np.testing.assert_allclose(back[0], _hist_of(expected), atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_rect_histograms_vertical_edges_weigh_zero(backend: str) -> None:
    """a = (2, 1), b = (2, 4), height 2: d = (0, 1), n = (-1, 0), h = 1. s = y - 1 in [0, 3]
    -> y = 1..4; q = -(x - 2): x = 1, 2, 3 are inside, but on the edges |q| = h so k = 0:
    only column 2 counts, weight 1 each."""
    hist = rect_histograms(_IDS, 40, [[2.0, 1.0]], [[2.0, 4.0]], 2.0, backend=backend)
    np.testing.assert_allclose(hist[0], _hist_of({(2, y): 1.0 for y in range(1, 5)}), atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_rect_histograms_diagonal_3_4_5(backend: str) -> None:
    """a = (0, 0), b = (3, 4): L = 5, d = (0.6, 0.8), n = (-0.8, 0.6), height 2 (h = 1).
    s = 0.6 x + 0.8 y, q = -0.8 x + 0.6 y, k = 1 - q^2, the pixels with s in [0, 5], |q| < 1:
      (0,0) s 0   q 0    -> 1       (1,0) s 0.6 q -0.8 -> 0.36    (0,1) s 0.8 q 0.6 -> 0.64
      (1,1) s 1.4 q -0.2 -> 0.96    (1,2) s 2.2 q 0.4  -> 0.84    (2,2) s 2.8 q -0.4 -> 0.84
      (2,3) s 3.6 q 0.2  -> 0.96    (3,3) s 4.2 q -0.6 -> 0.64    (2,4) s 4.4 q 0.8 -> 0.36
      (3,4) s 5   q 0    -> 1  (s = L: included)
    (2,1) and (1,3) sit on the edges (|q| = 1, k = 0); (3,2), (0,2), (4,4), ... are outside.
    Total 7.6."""
    expected = {
        (0, 0): 1.0, (1, 0): 0.36, (0, 1): 0.64, (1, 1): 0.96, (1, 2): 0.84,
        (2, 2): 0.84, (2, 3): 0.96, (3, 3): 0.64, (2, 4): 0.36, (3, 4): 1.0,
    }  # fmt: skip
    hist = rect_histograms(_IDS, 40, [[0.0, 0.0]], [[3.0, 4.0]], 2.0, backend=backend)
    np.testing.assert_allclose(hist[0], _hist_of(expected), atol=1e-12)
    assert hist.sum() == pytest.approx(7.6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_rect_histograms_short_clipped_and_nonfinite(backend: str) -> None:
    """a = b = (2, 2), height 3: shorter than 1 px, so 1 px long along +x: x = 2, 3 (s in
    [0, 1]), rows 1..3 with weights 5/9, 1, 5/9. A rectangle (6, 0) -> (10, 0), height 3, runs
    off the image (width 8, top row 0): only x = 6, 7 on rows 0 (k 1) and 1 (k 5/9) count.
    A non-finite row gives an empty histogram."""
    a = np.array([[2.0, 2.0], [6.0, 0.0], [np.nan, 1.0]])
    b = np.array([[2.0, 2.0], [10.0, 0.0], [3.0, 3.0]])
    hist = rect_histograms(_IDS, 40, a, b, 3.0, backend=backend)
    short = {(x, 2): 1.0 for x in (2, 3)} | {(x, y): 5 / 9 for x in (2, 3) for y in (1, 3)}
    clipped = {(6, 0): 1.0, (7, 0): 1.0, (6, 1): 5 / 9, (7, 1): 5 / 9}
    np.testing.assert_allclose(hist[0], _hist_of(short), atol=1e-12)
    np.testing.assert_allclose(hist[1], _hist_of(clipped), atol=1e-12)
    np.testing.assert_array_equal(hist[2], np.zeros(40))


# A 5 x 8 BGR image for the 2-bins-per-channel RGB binner: bin = 4 [B >= 128] + 2 [G >= 128]
# + [R >= 128]. Black background (bin 0); row 2 red (0, 0, 200) -> bin 1 except x = 5, green
# (0, 200, 0) -> bin 2; rows 1 and 3 white -> bin 7.
_BGR = np.zeros((5, 8, 3), np.uint8)
_BGR[2] = (0, 0, 200)
_BGR[2, 5] = (0, 200, 0)
_BGR[1] = _BGR[3] = (255, 255, 255)
_RGB2 = ColourBinner("rgb", rgb_bins=2)


@pytest.mark.parametrize("backend", BACKENDS)
def test_rect_histograms_of_a_painted_image(backend: str) -> None:
    """a = (1, 2), b = (5, 2), height 3 (pixels as in the axis-aligned test): row 2, x = 1..4
    red (bin 1, 4 x 1), x = 5 green (bin 2, 1); rows 1, 3 white (bin 7, 10 x 5/9 = 50/9).
    Through FrameBins (binned on demand by the numba kernel) and the plain bin image alike."""
    expected = np.zeros(8)
    expected[[1, 2, 7]] = [4.0, 1.0, 50 / 9]
    for bins in (_RGB2.frame(_BGR), _RGB2(_BGR)):
        hist = rect_histograms(bins, 8, [[1.0, 2.0]], [[5.0, 2.0]], 3.0, backend=backend)
        np.testing.assert_allclose(hist[0], expected, atol=1e-12)


def test_bhattacharyya_by_hand() -> None:
    """BC = sum sqrt(p q), p the normalised histogram, q = (1/4, 3/4, 0, 0):
    (4, 0, 0, 0) -> p = (1, 0, 0, 0): sqrt(1/4) = 1/2.
    (1, 1, 1, 1) -> p = 1/4 each: 1/4 + sqrt(3)/4 = (1 + sqrt 3) / 4.
    (2, 6, 0, 0) -> p = q: 1. (0, 0, 5, 1) -> disjoint: 0. (0, 0, 0, 0): empty, 0."""
    ref = np.array([0.25, 0.75, 0.0, 0.0])
    hist = np.array([[4.0, 0, 0, 0], [1, 1, 1, 1], [2, 6, 0, 0], [0, 0, 5, 1], [0, 0, 0, 0]])
    np.testing.assert_allclose(
        bhattacharyya(hist, ref), [0.5, (1 + math.sqrt(3)) / 4, 1.0, 0.0, 0.0], atol=1e-12
    )


def test_rect_corners_by_hand() -> None:
    """Order a + n h, b + n h, b - n h, a - n h, n = (-d_y, d_x), h = height / 2.
    (1, 2) -> (5, 2), height 4: n = (0, 1), h = 2 -> (1, 4), (5, 4), (5, 0), (1, 0).
    (0, 0) -> (3, 4), height 2: n h = (-0.8, 0.6) -> (-0.8, 0.6), (2.2, 4.6), (3.8, 3.4),
    (0.8, -0.6). (2, 2) -> (2, 2): 1 px along +x, b = (3, 2), n = (0, 1), height 2 ->
    (2, 3), (3, 3), (3, 1), (2, 1)."""
    a = np.array([[1.0, 2.0], [0.0, 0.0], [2.0, 2.0]])
    b = np.array([[5.0, 2.0], [3.0, 4.0], [2.0, 2.0]])
    np.testing.assert_allclose(
        rect_corners(a, b, 4.0)[0], [[1, 4], [5, 4], [5, 0], [1, 0]], atol=1e-12
    )
    two = rect_corners(a[1:], b[1:], 2.0)
    np.testing.assert_allclose(
        two[0], [[-0.8, 0.6], [2.2, 4.6], [3.8, 3.4], [0.8, -0.6]], atol=1e-12
    )
    np.testing.assert_allclose(two[1], [[2, 3], [3, 3], [3, 1], [2, 1]], atol=1e-12)
    # One a against three b's broadcasts to (3, 4, 2).
    assert rect_corners(a[0], b, 4.0).shape == (3, 4, 2)


# The painted image above, scored with hand-set tables for joint 1. Bins of the rectangle
# (1, 2) -> (5, 2), height 3: bin 1: 4, bin 2: 1, bin 7: 50/9.
_LOG_ODDS = np.array([-1.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.5])


def _model(score: str, end_offsets=None, backend: str = "numpy") -> AppearanceModel:
    ref = np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5])
    return AppearanceModel(
        binner=_RGB2,
        refs={0: ref, 1: ref},
        arm_height=3.0,
        likelihood_lambda=0.03 if score == "log_odds" else 20.0,
        end_cap=False,
        end_cap_length=8.0,
        end_cap_weight=20.0,
        backend=backend,
        log_odds={0: _LOG_ODDS, 1: _LOG_ODDS} if score == "log_odds" else None,
        score=score,
        end_offsets=end_offsets,
    )


@pytest.mark.parametrize("backend", BACKENDS)
def test_log_odds_score_by_hand(backend: str) -> None:
    """log L = lambda (hist . log_odds) / height. hist . log_odds = 4*2 + 1*1 + (50/9)*0.5
    = 9 + 25/9 = 106/9; times 0.03 / 3 -> 106/900. Invisible: -inf."""
    model = _model("log_odds", backend=backend)
    bins = model.frame_bins(_BGR)
    ll = model.log_likelihood(
        bins, 1, np.array([1.0, 2.0]), np.array([[5.0, 2.0], [5.0, 2.0]]), np.array([True, False])
    )
    assert ll[0] == pytest.approx(106 / 900, rel=1e-12)
    assert ll[1] == -np.inf


@pytest.mark.parametrize("backend", BACKENDS)
def test_log_odds_end_offsets_extend_the_rectangle(backend: str) -> None:
    """end_offsets[1] = 2: b moves 2 px along d = (1, 0), to (7, 2): x = 1..7. Row 2: red at
    x = 1..4, 6, 7 (bin 1: 6), green at 5 (bin 2: 1); rows 1, 3 white (bin 7: 14 x 5/9 = 70/9).
    hist . log_odds = 12 + 1 + 35/9 = 152/9 -> 0.03 * 152/9 / 3 = 152/900.
    end_offsets[1] = -2: b = (3, 2), x = 1..3: bin 1: 3, bin 7: 30/9 -> 6 + 15/9 = 69/9 ->
    69/900."""
    extended = np.zeros(8)
    extended[[1, 2, 7]] = [6.0, 1.0, 70 / 9]
    hist = rect_histograms(_RGB2(_BGR), 8, [[1.0, 2.0]], [[7.0, 2.0]], 3.0, backend=backend)
    np.testing.assert_allclose(hist[0], extended, atol=1e-12)
    for offset, value in ((2.0, 152 / 900), (-2.0, 69 / 900), (0.0, 106 / 900)):
        model = _model("log_odds", {1: offset}, backend=backend)
        ll = model.log_likelihood(
            model.frame_bins(_BGR), 1, np.array([1.0, 2.0]), np.array([5.0, 2.0]), np.array([True])
        )
        assert ll[0] == pytest.approx(value, rel=1e-12), offset


@pytest.mark.parametrize("backend", BACKENDS)
def test_root_patch_and_bhattacharyya_score_by_hand(backend: str) -> None:
    """Root: a square patch 2 * arm_height = 6 wide around the joint, as the rectangle
    (x - 3, y) -> (x + 3, y), height 6 (h = 3). Around (3, 2): x = 0..6, |y - 2| <= 3 -> rows
    0..4; k = 1 - (q/3)^2: row 2: 1, rows 1, 3: 8/9, rows 0, 4: 5/9. Bins: row 2 red at
    0..4, 6 (6 x 1), green at 5 (1); rows 1, 3 white (14 x 8/9 = 112/9); rows 0, 4 black
    (14 x 5/9 = 70/9). Log-odds: (-70/9 + 12 + 1 + 56/9) / 6 * 0.03 = (103/9)/200 = 103/1800.
    Bhattacharyya (lambda 20) of the limb rectangle (1, 2) -> (5, 2): total 4 + 1 + 50/9 =
    95/9; p = (36, 9, 50)/95 on bins 1, 2, 7; ref (1/2 on bins 1 and 7):
    BC = sqrt(18/95) + sqrt(25/95) = (3 sqrt 2 + 5) / sqrt 95; log L = -20 (1 - BC)."""
    root = _model("log_odds", {1: 2.0}, backend=backend)
    ll = root.log_likelihood(
        root.frame_bins(_BGR), 0, np.zeros(2), np.array([3.0, 2.0]), np.array([True]), root=True
    )
    assert ll[0] == pytest.approx(103 / 1800, rel=1e-12)
    paper = _model("bhattacharyya", backend=backend)
    ll = paper.log_likelihood(
        paper.frame_bins(_BGR), 1, np.array([1.0, 2.0]), np.array([5.0, 2.0]), np.array([True])
    )
    bc = (3 * math.sqrt(2) + 5) / math.sqrt(95)
    assert ll[0] == pytest.approx(-20 * (1 - bc), rel=1e-12)


def test_smoothed_by_hand() -> None:
    """(hist + alpha) / (sum + alpha * bins): (0, 2, 5) -> (1, 3, 6) / 10; alpha 0.5 ->
    (0.5, 2.5, 5.5) / 8.5."""
    np.testing.assert_allclose(_smoothed(np.array([0.0, 2.0, 5.0])), [0.1, 0.3, 0.6])
    np.testing.assert_allclose(
        _smoothed(np.array([0.0, 2.0, 5.0]), alpha=0.5), [0.5 / 8.5, 2.5 / 8.5, 5.5 / 8.5]
    )


def test_log_odds_by_hand() -> None:
    """limb = 0.95 * normalised(limb_hist) + 0.05 * background; log(limb / background)
    clipped to +-3.
    background (0.5, 0.3, 0.2), limb_hist (0, 0, 4) -> limb (0.025, 0.015, 0.96):
      log 0.05, log 0.05, log 4.8 (a colour never on the limb gets log LIMB_MIX).
    background (0.98, 0.01, 0.01), limb_hist (0, 1, 0) -> limb (0.049, 0.9505, 0.0005):
      log 0.05, log 95.05 = 4.55 -> clipped to 3, log 0.05."""
    assert (LIMB_MIX, LOG_ODDS_CLIP) == (0.05, 3.0)
    np.testing.assert_allclose(
        _log_odds(np.array([0.0, 0.0, 4.0]), np.array([0.5, 0.3, 0.2])),
        [math.log(0.05), math.log(0.05), math.log(4.8)],
    )
    np.testing.assert_allclose(
        _log_odds(np.array([0.0, 1.0, 0.0]), np.array([0.98, 0.01, 0.01])),
        [math.log(0.05), 3.0, math.log(0.05)],
    )
