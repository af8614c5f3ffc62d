"""The stage parts of jcmm_viz.parts, checked against numbers solved by hand.

Every expected value is a literal or a short closed form derived in the test's docstring or
comments, never computed by calling the code under test. Fixtures have a few particles; the
randomness comes from stub generators whose draws are chosen. tests/test_by_hand.py already
checks the motion.py functions the parts call (sphere_push, systematic_resample, ...).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jcmm_viz import synth
from jcmm_viz.camera import Camera
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.errors import TrackingError
from jcmm_viz.filters import JCMMPF, ArmModel
from jcmm_viz.motion import LeastSquaresSpeed, RidgeSpeed
from jcmm_viz.parts import (
    BRANCH_TIE,
    AnnealedRefinement,
    BayesWeighting,
    ChildLookahead,
    DepthBranchMean,
    ESSResampling,
    OnSphere,
    Prediction,
    RootStepBound,
    SphereConstraint,
    Unconstrained,
    WeightedMean,
    check_combinations,
    compose,
    tracked_joints,
)
from jcmm_viz.pipeline import track
from jcmm_viz.scoring import JointScores
from jcmm_viz.skeleton import Skeleton

LOG2 = math.log(2.0)


class _StubRng:
    """An rng stand-in: ``random()`` returns ``u``; ``standard_normal(shape)`` returns the next
    of the chosen ``normals`` (zeros once they run out). Records every call."""

    def __init__(self, u: float = 0.5, normals=()):
        self.u = u
        self.normals = [np.asarray(n, dtype=np.float64) for n in normals]
        self.random_calls = 0
        self.normal_shapes: list[tuple[int, ...]] = []

    def random(self) -> float:
        self.random_calls += 1
        return self.u

    def standard_normal(self, shape):
        shape = tuple(shape)
        self.normal_shapes.append(shape)
        if self.normals:
            return self.normals.pop(0).reshape(shape)
        return np.zeros(shape)


def _camera(eye, target, image_size=(64, 48), focal=60.0) -> Camera:
    """A pinhole camera like tests/conftest.py's ``clip_camera`` (world z up)."""
    width, height = image_size
    K = [[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]]
    return Camera.look_at(eye=eye, target=target, up=[0.0, 0.0, 1.0], K=K, image_size=image_size)


def clip_camera() -> Camera:
    """tests/conftest.py's camera: 64x48 px, f = 60 px, at (0, -2500, 1200) looking along +y."""
    return _camera([0.0, -2500.0, 1200.0], [0.0, 0.0, 1200.0])


# ============================================================================ weigh (Eqn 6)


def test_bayes_weighting_prior_times_likelihood() -> None:
    """w ∝ w_prev * L: (0.5, 0.25, 0.25) * (1, 2, 2) = (0.5, 0.5, 0.5) -> 1/3 each."""
    w, ok = BayesWeighting()(np.array([0.5, 0.25, 0.25]), np.array([0.0, LOG2, LOG2]))
    np.testing.assert_allclose(w, [1 / 3, 1 / 3, 1 / 3], rtol=1e-12)
    assert ok is True


def test_bayes_weighting_zero_prior_stays_zero() -> None:
    """(0, 0.5, 0.5) * (10, 1, 3) = (0, 0.5, 1.5) -> (0, 1/4, 3/4): the best-scoring particle
    had weight 0 and keeps it (log 0 = -inf)."""
    w, ok = BayesWeighting()(np.array([0.0, 0.5, 0.5]), np.log([10.0, 1.0, 3.0]))
    np.testing.assert_allclose(w, [0.0, 0.25, 0.75], rtol=1e-12)
    assert w[0] == 0.0
    assert ok is True


def test_bayes_weighting_all_impossible_is_uniform_and_not_ok() -> None:
    """Every L = 0: no posterior; the weights are uniform 1/4 and ok is False (the fallback)."""
    w, ok = BayesWeighting()(np.array([0.1, 0.2, 0.3, 0.4]), np.full(4, -np.inf))
    np.testing.assert_array_equal(w, [0.25] * 4)
    assert ok is False


@pytest.mark.parametrize(
    "ll", [[0.0, math.log(5.0), -np.inf], [-np.inf, -np.inf, -np.inf], [1e3, -1e3, 0.0]]
)
def test_bayes_weighting_start_frame_is_uniform_whatever_the_scores(ll) -> None:
    """prior None (the start frame, the pose is given): 1/3 each, ok True, even when every
    particle scored zero."""
    w, ok = BayesWeighting()(None, np.array(ll))
    np.testing.assert_array_equal(w, [1 / 3] * 3)
    assert ok is True


def test_bayes_weighting_uniform_prior_is_the_normalised_likelihood() -> None:
    """Right after resampling (SPF): L = (1, 3, 0, 4) -> (1, 3, 0, 4) / 8; all zero -> uniform,
    ok False."""
    weigh = BayesWeighting()
    w, ok = weigh.uniform_prior(np.log([1.0, 3.0, 1.0, 4.0]) + [0, 0, -np.inf, 0])
    np.testing.assert_allclose(w, [0.125, 0.375, 0.0, 0.5], rtol=1e-12)
    assert ok is True
    # The same as Eqn 6 with a uniform prior.
    w2, _ = weigh(np.full(4, 0.25), np.log([1.0, 3.0, 1.0, 4.0]) + [0, 0, -np.inf, 0])
    np.testing.assert_allclose(w2, [0.125, 0.375, 0.0, 0.5], rtol=1e-12)
    w, ok = weigh.uniform_prior(np.full(2, -np.inf))
    np.testing.assert_array_equal(w, [0.5, 0.5])
    assert ok is False


# ============================================================================ estimate (Eqn 7)


def test_weighted_mean_eqn7() -> None:
    """0.5 (0, 0, 0) + 0.25 (4, 8, 12) + 0.25 (8, -4, 4) = (3, 1, 4); the particles come back
    untouched (the same array)."""
    particles = np.array([[0.0, 0.0, 0.0], [4.0, 8.0, 12.0], [8.0, -4.0, 4.0]])
    estimate, out = WeightedMean()(
        particles, np.array([0.5, 0.25, 0.25]), np.zeros(3), 5.0, np.zeros(3)
    )
    np.testing.assert_allclose(estimate, [3.0, 1.0, 4.0], rtol=0, atol=1e-12)
    assert out is particles


# ----------------------------------------------------------------------------- depth branches
#
# Camera centre c = 0, sphere centre m = (0, 1250, 0), radius r = 850; |m|^2 = 1562500.
# A unit ray d from c meets the sphere at t = d.m ± sqrt((d.m)^2 - |m|^2 + r^2):
#   d1 = (0, 1, 0):      d.m = 1250, sqrt(1562500 - 1562500 + 722500) = 850 -> t = 400, 2100
#                        near (0, 400, 0),      far (0, 2100, 0)
#   d2 = (0.6, 0.8, 0):  d.m = 1000, sqrt(1000000 - 1562500 + 722500) = 400 -> t = 600, 1400
#                        near (360, 480, 0),    far (840, 1120, 0)
#   d3 = (0, 0.8, 0.6):  near (0, 480, 360),    far (0, 1120, 840)
#   d4 = (-0.6, 0.8, 0): near (-360, 480, 0),   far (-840, 1120, 0)
# Check: |(840, 1120 - 1250, 0)|^2 = 705600 + 16900 = 722500 = 850^2.
# Side ((x - m).(x - c) >= 0 is far): (0, 2100, 0): (0, 850, 0).(0, 2100, 0) > 0, far;
# (360, 480, 0): (360, -770, 0).(360, 480, 0) = 129600 - 369600 < 0, near.
# Mirroring along the ray: t -> 2 d.m - t (the two roots sum to 2 d.m): 400 <-> 2100, ...

_M = np.array([0.0, 1250.0, 0.0])
_R = 850.0
_NEAR = {
    1: [0.0, 400.0, 0.0],
    2: [360.0, 480.0, 0.0],
    3: [0.0, 480.0, 360.0],
    4: [-360.0, 480.0, 0.0],
}
_FAR = {
    1: [0.0, 2100.0, 0.0],
    2: [840.0, 1120.0, 0.0],
    3: [0.0, 1120.0, 840.0],
    4: [-840.0, 1120.0, 0.0],
}
# Particles: far on rays 1 and 2, near on rays 3 and 4.
_CLOUD = np.array([_FAR[1], _FAR[2], _NEAR[3], _NEAR[4]])


def _origin_camera() -> Camera:
    """A camera at the origin looking along +y (image 400 x 400, f = 100 px)."""
    return _camera([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], image_size=(400, 400), focal=100.0)


def test_depth_branch_fixture_is_on_the_sphere() -> None:
    """The hand-solved hits are on the sphere and on their rays (a check of the fixture)."""
    for k, d in {1: (0, 1, 0), 2: (0.6, 0.8, 0), 3: (0, 0.8, 0.6), 4: (-0.6, 0.8, 0)}.items():
        for point in (_NEAR[k], _FAR[k]):
            assert np.linalg.norm(np.subtract(point, _M)) == pytest.approx(_R, rel=1e-12)
            np.testing.assert_allclose(np.array(point) / np.linalg.norm(point), d, atol=1e-12)


def test_depth_branch_heavy_far_side_mirrors_the_near_particles() -> None:
    """Weights (0.5, 0.3, 0.1, 0.1): far weight 0.8, |0.8 - 0.5| = 0.3 > 0.25, far is kept even
    though the previous estimate was near. Particles 2, 3 mirror to the far hits of rays 3, 4:
    (0, 1120, 840), (-840, 1120, 0). Estimate 0.5 (0, 2100, 0) + 0.3 (840, 1120, 0) +
    0.1 (0, 1120, 840) + 0.1 (-840, 1120, 0) = (252 - 84, 1050 + 336 + 224, 84)
    = (168, 1610, 84). The input cloud is not modified."""
    camera = _origin_camera()
    np.testing.assert_allclose(camera.centre_world, 0.0, atol=1e-12)
    part = DepthBranchMean(camera.centre_world)
    assert part.tie == BRANCH_TIE == 0.25
    cloud = _CLOUD.copy()
    weights = np.array([0.5, 0.3, 0.1, 0.1])
    for previous in (_NEAR[1], _FAR[1]):
        estimate, mirrored = part(cloud, weights, _M, _R, np.array(previous))
        np.testing.assert_allclose(estimate, [168.0, 1610.0, 84.0], rtol=1e-12)
        np.testing.assert_allclose(
            mirrored, [_FAR[1], _FAR[2], _FAR[3], _FAR[4]], rtol=1e-12, atol=1e-9
        )
        np.testing.assert_array_equal(cloud, _CLOUD)
    # Same ray, same pixel: the likelihood cannot tell the mirrored particle from the original.
    np.testing.assert_allclose(camera.project(mirrored)[0], camera.project(cloud)[0], atol=1e-9)


def test_depth_branch_heavy_near_side_mirrors_the_far_particles() -> None:
    """Weights (0.1, 0.1, 0.4, 0.4): far weight 0.2, near kept whatever the previous side.
    Particles 0, 1 mirror to (0, 400, 0), (360, 480, 0). Estimate 0.1 (0, 400, 0) +
    0.1 (360, 480, 0) + 0.4 (0, 480, 360) + 0.4 (-360, 480, 0)
    = (36 - 144, 40 + 48 + 192 + 192, 144) = (-108, 472, 144)."""
    part = DepthBranchMean(np.zeros(3))
    for previous in (_NEAR[1], _FAR[1]):
        estimate, mirrored = part(
            _CLOUD, np.array([0.1, 0.1, 0.4, 0.4]), _M, _R, np.array(previous)
        )
        np.testing.assert_allclose(estimate, [-108.0, 472.0, 144.0], rtol=1e-12)
        np.testing.assert_allclose(mirrored, [_NEAR[1], _NEAR[2], _NEAR[3], _NEAR[4]], atol=1e-9)


def test_depth_branch_tie_keeps_the_previous_side() -> None:
    """Weights (0.4, 0.2, 0.2, 0.2): far weight 0.6, within 0.25 of one half: a tie.
    Previous far (0, 2100, 0): far kept, particles 2, 3 mirrored to far; estimate
    0.4 (0, 2100, 0) + 0.2 ((840, 1120, 0) + (0, 1120, 840) + (-840, 1120, 0))
    = (0, 840 + 672, 168) = (0, 1512, 168).
    Previous near (0, 400, 0): near kept, particles 0, 1 mirrored to (0, 400, 0),
    (360, 480, 0); estimate 0.4 (0, 400, 0) + 0.2 ((360, 480, 0) + (0, 480, 360) +
    (-360, 480, 0)) = (0, 160 + 288, 72) = (0, 448, 72)."""
    part = DepthBranchMean(np.zeros(3))
    weights = np.array([0.4, 0.2, 0.2, 0.2])
    estimate, mirrored = part(_CLOUD, weights, _M, _R, np.array(_FAR[1]))
    np.testing.assert_allclose(estimate, [0.0, 1512.0, 168.0], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(mirrored, [_FAR[1], _FAR[2], _FAR[3], _FAR[4]], atol=1e-9)
    estimate, mirrored = part(_CLOUD, weights, _M, _R, np.array(_NEAR[1]))
    np.testing.assert_allclose(estimate, [0.0, 448.0, 72.0], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(mirrored, [_NEAR[1], _NEAR[2], _NEAR[3], _NEAR[4]], atol=1e-9)


def test_depth_branch_tie_boundary_and_decisive_weight() -> None:
    """Far weight 0.75 = 0.5 + 0.25 exactly (binary-exact weights 0.5 + 0.25): "within" the
    tie, so the previous side wins (near here). Far weight 0.8 keeps far whatever the previous
    (tested above); a tie of 0 makes 0.6 decisive."""
    weights = np.array([0.5, 0.25, 0.125, 0.125])
    _, mirrored = DepthBranchMean(np.zeros(3))(_CLOUD, weights, _M, _R, np.array(_NEAR[1]))
    np.testing.assert_allclose(mirrored, [_NEAR[1], _NEAR[2], _NEAR[3], _NEAR[4]], atol=1e-9)
    strict = DepthBranchMean(np.zeros(3), tie=0.0)
    _, mirrored = strict(_CLOUD, np.array([0.4, 0.2, 0.2, 0.2]), _M, _R, np.array(_NEAR[1]))
    np.testing.assert_allclose(mirrored, [_FAR[1], _FAR[2], _FAR[3], _FAR[4]], atol=1e-9)


def test_depth_branch_root_gets_the_plain_mean() -> None:
    """Radius NaN (a root, no sphere): Eqn 7 as written, the cloud returned as is:
    0.5 (0, 2100, 0) + 0.5 (0, 480, 360) = (0, 1290, 180)."""
    cloud = np.array([_FAR[1], _NEAR[3]])
    estimate, out = DepthBranchMean(np.zeros(3))(
        cloud, np.array([0.5, 0.5]), np.full(3, np.nan), float("nan"), np.array(_NEAR[1])
    )
    np.testing.assert_allclose(estimate, [0.0, 1290.0, 180.0], rtol=1e-12)
    assert out is cloud


def test_depth_branch_per_particle_centres() -> None:
    """SPF: each combination has its own parent position. Particle 0 on the sphere around
    m = (0, 1250, 0) (far hit of d1, (0, 2100, 0)); particles 1, 2 around m' = (0, 0, 1250),
    the same numbers with y and z swapped: ray (0, 0, 1) hits at 400 (near) and 2100, ray
    (0.6, 0, 0.8) at (360, 0, 480) and (840, 0, 1120) (far). Particle 1 = (0, 0, 400) is near
    around its own centre ((0, 0, -850).(0, 0, 400) < 0; around m it would count as far,
    (0, -1250, 400).(0, 0, 400) > 0). Weights (0.6, 0.2, 0.2): far weight 0.8, far kept,
    particle 1 mirrored along its ray with its own centre: t = 2 * 1250 - 400 = 2100,
    (0, 0, 2100). Estimate 0.6 (0, 2100, 0) + 0.2 (0, 0, 2100) + 0.2 (840, 0, 1120)
    = (168, 1260, 420 + 224) = (168, 1260, 644)."""
    m2 = np.array([0.0, 0.0, 1250.0])
    cloud = np.array([_FAR[1], [0.0, 0.0, 400.0], [840.0, 0.0, 1120.0]])
    centres = np.array([_M, m2, m2])
    estimate, mirrored = DepthBranchMean(np.zeros(3))(
        cloud, np.array([0.6, 0.2, 0.2]), _M, _R, np.array(_FAR[1]), centres
    )
    np.testing.assert_allclose(estimate, [168.0, 1260.0, 644.0], rtol=1e-12)
    np.testing.assert_allclose(
        mirrored, [_FAR[1], [0.0, 0.0, 2100.0], [840.0, 0.0, 1120.0]], atol=1e-9
    )


def test_on_sphere_pulls_the_mean_back_onto_the_sphere() -> None:
    """Sphere centre (1, 2, 3), radius 5; points at offsets (3, 4, 0) and (-3, 4, 0). Their
    mean offset (0, 4, 0) lies inside; pushed radially to (0, 5, 0): the estimate (1, 7, 3).
    Radius NaN (a root): the mean (1, 6, 3) is left where it is."""
    centre = np.array([1.0, 2.0, 3.0])
    particles = centre + np.array([[3.0, 4.0, 0.0], [-3.0, 4.0, 0.0]])
    weights = np.array([0.5, 0.5])
    part = OnSphere(WeightedMean())
    estimate, out = part(particles, weights, centre, 5.0, centre)
    np.testing.assert_allclose(estimate, [1.0, 7.0, 3.0], rtol=1e-12)
    assert out is particles
    estimate, _ = part(particles, weights, np.full(3, np.nan), float("nan"), centre)
    np.testing.assert_allclose(estimate, [1.0, 6.0, 3.0], rtol=1e-12)


def test_on_sphere_around_the_depth_branch() -> None:
    """OnSphere(DepthBranchMean) on the tie fixture with the previous estimate far: the branch
    mean (0, 1512, 168) is (0, 262, 168) from m, |.| = sqrt(68644 + 28224) = sqrt(96868);
    pushed to m + 850 (0, 262, 168) / sqrt(96868). The mirrored cloud is passed through."""
    estimate, mirrored = OnSphere(DepthBranchMean(np.zeros(3)))(
        _CLOUD, np.array([0.4, 0.2, 0.2, 0.2]), _M, _R, np.array(_FAR[1])
    )
    expected = _M + 850.0 * np.array([0.0, 262.0, 168.0]) / math.sqrt(96868.0)
    np.testing.assert_allclose(estimate, expected, rtol=1e-12)
    np.testing.assert_allclose(mirrored, [_FAR[1], _FAR[2], _FAR[3], _FAR[4]], atol=1e-9)


# ============================================================================ resample


def test_ess_resampling_below_threshold_resamples() -> None:
    """N = 4, threshold 0.5: resample when ESS < 2. Weights (0.7, 0.1, 0.1, 0.1):
    sum w^2 = 0.49 + 0.03 = 0.52, ESS = 1/0.52 = 1.923 < 2. Systematic with u = 0.5:
    positions (0.5 + k) / 4 = 0.125, 0.375, 0.625, 0.875 against the cumulative
    (0.7, 0.8, 0.9, 1.0) -> indices 0, 0, 0, 2; weights then uniform 1/4."""
    particles = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]])
    rng = _StubRng(u=0.5)
    out, weights, ess, resampled = ESSResampling(0.5)(
        particles, np.array([0.7, 0.1, 0.1, 0.1]), rng
    )
    assert resampled is True
    assert ess == pytest.approx(1 / 0.52, rel=1e-12)
    np.testing.assert_array_equal(out, [[0.0, 0, 0], [0.0, 0, 0], [0.0, 0, 0], [2.0, 0, 0]])
    np.testing.assert_array_equal(weights, [0.25] * 4)
    assert rng.random_calls == 1
    # u = 0.9: positions 0.225, 0.475, 0.725, 0.975 -> 0, 0, 1, 3.
    out, *_ = ESSResampling(0.5)(particles, np.array([0.7, 0.1, 0.1, 0.1]), _StubRng(u=0.9))
    np.testing.assert_array_equal(out[:, 0], [0.0, 0.0, 1.0, 3.0])


@pytest.mark.parametrize(
    ("weights", "ess"),
    [
        ([0.4, 0.2, 0.2, 0.2], 1 / 0.28),  # 0.16 + 0.12 = 0.28, ESS 3.57 >= 2
        ([0.5, 0.5, 0.0, 0.0], 2.0),  # 0.25 + 0.25 = 0.5, ESS = 2 exactly: not under 2
    ],
)
def test_ess_resampling_at_or_above_threshold_keeps(weights, ess) -> None:
    """ESS >= threshold * N: the particles and weights come back as they are, no draw."""
    particles = np.arange(12.0).reshape(4, 3)
    weights = np.array(weights)
    rng = _StubRng()
    out, w, got_ess, resampled = ESSResampling(0.5)(particles, weights, rng)
    assert resampled is False
    assert got_ess == pytest.approx(ess, rel=1e-12)
    assert out is particles and w is weights
    assert rng.random_calls == 0


# ============================================================================ predict (Eqn 9)


def test_prediction_eqn9_with_fixed_noise() -> None:
    """x_t = x_{t-1} + mu + std * n. std 2 (sigma = 4), mu (10, 0, -1), n chosen:
    (0, 0, 0) + (10, 0, -1) + 2 (1, -1, 0) = (12, -2, -1)
    (5, 5, 5) + (10, 0, -1) + 2 (0.5, 2, -2) = (16, 9, 0).
    A root uses root_std 0.5: (0, 0, 0) + mu + 0.5 (1, -1, 0) = (10.5, -0.5, -1)."""
    particles = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, 5.0]])
    noise = [[1.0, -1.0, 0.0], [0.5, 2.0, -2.0]]
    mu = np.array([10.0, 0.0, -1.0])
    part = Prediction(2.0, 0.5, lambda: None)
    rng = _StubRng(normals=[noise])
    out = part(particles, mu, root=False, rng=rng)
    np.testing.assert_array_equal(out, [[12.0, -2.0, -1.0], [16.0, 9.0, 0.0]])
    assert rng.normal_shapes == [(2, 3)]
    out = part(particles, mu, root=True, rng=_StubRng(normals=[noise]))
    np.testing.assert_array_equal(out, [[10.5, -0.5, -1.0], [15.25, 6.0, 3.0]])
    np.testing.assert_array_equal(particles, [[0.0, 0.0, 0.0], [5.0, 5.0, 5.0]])


# ============================================================================ constrain (Eqn 10)


def test_sphere_constraint_and_unconstrained() -> None:
    """Radius 10 around (0, 0, 0): (3, 4, 0) -> (6, 8, 0). Per-particle centres:
    (10, 0, 5) around (10, 0, 0) -> (10, 0, 10). A point on its centre takes its direction
    from the rng: draw (0, 0, -2) -> centre + (0, 0, -10). Unconstrained (a root) returns the
    very points whatever the centre and radius."""
    part = SphereConstraint()
    np.testing.assert_allclose(part(np.array([[3.0, 4.0, 0.0]]), np.zeros(3), 10.0), [[6, 8, 0]])
    points = np.array([[3.0, 4.0, 0.0], [10.0, 0.0, 5.0]])
    centres = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    np.testing.assert_allclose(part(points, centres, 10.0), [[6, 8, 0], [10, 0, 10]])
    rng = _StubRng(normals=[[[0.0, 0.0, -2.0]]])
    out = part(np.array([[1.0, 2.0, 3.0]]), np.array([1.0, 2.0, 3.0]), 10.0, rng=rng)
    np.testing.assert_allclose(out, [[1.0, 2.0, -7.0]])
    assert rng.normal_shapes == [(1, 3)]
    assert Unconstrained()(points, np.zeros(3), 10.0, rng=rng) is points
    assert Unconstrained()(points, np.full(3, np.nan), float("nan")) is points


# ============================================================================ root bound


def test_root_step_bound_holds_on_a_long_step() -> None:
    """clip_camera sees (0, 0, 1200) at the image centre. A step (0, 180, 240) is 300 mm, over
    max_step 150: not plausible, the previous estimate is kept (a copy), bounded."""
    previous = np.array([0.0, 0.0, 1200.0])
    estimate, bounded = RootStepBound(150.0, clip_camera())(
        previous + [0.0, 180.0, 240.0], previous
    )
    np.testing.assert_array_equal(estimate, previous)
    assert estimate is not previous
    assert bounded is True


def test_root_step_bound_recentres_the_cloud() -> None:
    """The cloud moves with the held estimate: particles + (held - unbounded); a non-finite
    shift puts every particle at the held estimate."""
    particles = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 20.0, 0.0]])
    unbounded = np.array([300.0, 0.0, 0.0])
    held = np.array([100.0, 5.0, 0.0])
    moved = RootStepBound.recentre(particles, unbounded, held)
    np.testing.assert_array_equal(
        moved, [[-200.0, 5.0, 0.0], [-190.0, 5.0, 0.0], [-200.0, 25.0, 0.0]]
    )
    lost = RootStepBound.recentre(particles, np.array([np.inf, 0.0, 0.0]), held)
    np.testing.assert_array_equal(lost, np.tile(held, (3, 1)))


def test_root_step_bound_leaves_a_short_step() -> None:
    """A step (30, 0, 40), 50 mm <= 150: the estimate as it is, not bounded. A step of exactly
    max_step (0, 90, 120) = 150 mm is not cut either."""
    previous = np.array([0.0, 0.0, 1200.0])
    part = RootStepBound(150.0, clip_camera())
    estimate, bounded = part(np.array([30.0, 0.0, 1240.0]), previous)
    np.testing.assert_array_equal(estimate, [30.0, 0.0, 1240.0])
    assert bounded is False
    estimate, bounded = part(np.array([0.0, 90.0, 1320.0]), previous)
    np.testing.assert_array_equal(estimate, [0.0, 90.0, 1320.0])
    assert bounded is False


@pytest.mark.parametrize(
    "estimate",
    [
        [np.nan, 0.0, 1200.0],  # non-finite
        [0.0, np.inf, 1200.0],  # non-finite
        [0.0, -3000.0, 1200.0],  # 500 mm behind the camera (eye y = -2500)
        [0.0, -2499.5, 1200.0],  # 0.5 mm in front: under MIN_DEPTH_MM = 1
        [2000.0, 0.0, 1200.0],  # u = 31.5 + 60 * 2000 / 2500 = 79.5 > 63.5: right of the image
        [0.0, 0.0, 3200.0],  # v = 23.5 - 60 * 2000 / 2500 = -24.5 < -0.5: above the image
    ],
)
def test_root_step_bound_keeps_the_previous_estimate(estimate) -> None:
    """Outside what the camera sees (max_step large, so only that rule acts): previous kept
    (a copy, not the caller's array), bounded."""
    previous = np.array([0.0, 0.0, 1200.0])
    out, bounded = RootStepBound(1e6, clip_camera())(np.array(estimate), previous)
    np.testing.assert_array_equal(out, [0.0, 0.0, 1200.0])
    assert out is not previous
    assert bounded is True


def test_root_stride_shortens_a_long_step_along_its_direction() -> None:
    """stride 30: a step (0, 30, 40) of 50 mm becomes (0, 18, 24), 30 mm the same way, not
    bounded (the cloud stays where it is); a step of 20 mm is left as it is; stride 0 leaves
    every step; a step over max_step is still held, once shortened it is not."""
    previous = np.array([0.0, 0.0, 1200.0])
    part = RootStepBound(150.0, clip_camera(), stride=30.0)
    out, bounded = part(previous + [0.0, 30.0, 40.0], previous)
    np.testing.assert_allclose(out, previous + [0.0, 18.0, 24.0], atol=1e-12)
    assert bounded is False
    out, bounded = part(previous + [0.0, 12.0, 16.0], previous)
    np.testing.assert_array_equal(out, previous + [0.0, 12.0, 16.0])
    far = previous + [0.0, 180.0, 240.0]  # 300 mm: held without a stride, shortened with one
    out, bounded = part(far, previous)
    np.testing.assert_allclose(out, previous + [0.0, 18.0, 24.0], atol=1e-12)
    assert bounded is False
    out, bounded = RootStepBound(150.0, clip_camera(), stride=0.0)(far, previous)
    assert bounded is True
    out, bounded = part(np.array([np.nan, 0.0, 1200.0]), previous)  # non-finite: held
    np.testing.assert_array_equal(out, previous)
    assert bounded is True


def test_a_moving_root_gets_its_stride() -> None:
    config = preset("robust")
    assert config.root_max_step == 0.0 and config.moving_root_max_step == 0.0
    assert config.moving_root_max_speed == 1800.0  # mm/s: a torso's speed, not a frame's
    moving = config.for_clip(root_moves=True, fps=60.0)
    assert moving.track_root and moving.root_max_step == 30.0  # the real footage's, exactly
    assert moving.for_clip(root_moves=True, fps=60.0) == moving
    assert config.for_clip(root_moves=True, fps=25.0).root_max_step == 72.0
    assert config.for_clip(root_moves=True).root_max_step == 0.0  # no rate: no speed bound
    assert config.for_clip(root_moves=False, fps=25.0).root_max_step == 0.0
    parts = compose(moving, clip_camera(), None)
    assert parts.bound_root.stride == 30.0
    # A per-frame stride still bounds it, the smaller of the two winning.
    both = config.replace(moving_root_max_step=50.0)
    assert both.moving_stride(25.0) == 50.0 and both.moving_stride(60.0) == 30.0
    assert config.replace(moving_root_max_speed=0.0).moving_stride(25.0) == 0.0


def test_root_step_bound_short_step_outside_keeps_previous() -> None:
    """previous (1400, 0, 1200) projects to u = 31.5 + 60 * 1400 / 2500 = 65.1, already
    outside; a step (100, 0, 0) is short, but (1500, 0, 1200) at u = 67.5 is outside too, so
    the previous estimate is returned."""
    previous = np.array([1400.0, 0.0, 1200.0])
    out, bounded = RootStepBound(150.0, clip_camera())(np.array([1500.0, 0.0, 1200.0]), previous)
    np.testing.assert_array_equal(out, previous)
    assert bounded is True


# ============================================================================ lookahead, refine


class _StubLikelihood:
    """A Likelihood whose scores are chosen: ``table[(observation, joint)]`` -> log-likelihoods.
    Records every ``score`` call as ``(observation, joint, points, parent)``."""

    def __init__(self, table):
        self.table = table
        self.calls: list[tuple] = []
        self.observed: list = []

    def observe(self, image):
        self.observed.append(image)
        return image

    def score(self, observation, joint, points, parent):
        points = np.array(points)
        self.calls.append(
            (observation, joint, points, None if parent is None else np.array(parent))
        )
        ll = np.array(self.table[(observation, joint)], dtype=np.float64)
        assert ll.shape == (len(points),)
        n = len(points)
        return JointScores(
            ll, np.isfinite(ll), np.zeros((n, 2)), None if parent is None else np.zeros(2)
        )

    def outline(self, joint, scores):
        return np.zeros((len(scores.log_likelihoods), 4, 2))


def test_child_lookahead_sums_the_finite_child_scores() -> None:
    """Joint particles P = (3, 4, 0), (0, 0, 5), (-6, 0, -8); child 1 guessed at g = 0 with
    bone 10: each guess pushed onto the sphere of radius 10 around its particle,
    P + 10 (g - P) / |g - P|: (3, 4, 0) + 2 (-3, -4, 0) = (-3, -4, 0); (0, 0, 5) + 2 (0, 0, -5)
    = (0, 0, -5); (-6, 0, -8) + (6, 0, 8) = (0, 0, 0). Child 2 guessed at (0, 0, 5) with bone 5:
    (3, 4, 0) -> (0, 0, 5) - (3, 4, 0) = (-3, -4, 5), |.| = sqrt(50), placed at
    P + 5 (-3, -4, 5) / sqrt(50); (0, 0, 5) sits on the guess -> +x: (5, 0, 5);
    (-6, 0, -8) -> (6, 0, 13) / sqrt(205) * 5 from P.
    Scores child 1 (log 2, -inf, 1), child 2 (0.5, 2, -inf); -inf counts 0:
    total (log 2 + 0.5, 2, 1), times weight 1.5."""
    points = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 5.0], [-6.0, 0.0, -8.0]])
    stub = _StubLikelihood({("obs", 1): [LOG2, -np.inf, 1.0], ("obs", 2): [0.5, 2.0, -np.inf]})
    children = ((1, np.zeros(3), 10.0), (2, np.array([0.0, 0.0, 5.0]), 5.0))
    extra = ChildLookahead(1.5)(stub, "obs", points, children)
    np.testing.assert_allclose(extra, [1.5 * (LOG2 + 0.5), 3.0, 1.5], rtol=1e-12)
    assert [(c[0], c[1]) for c in stub.calls] == [("obs", 1), ("obs", 2)]
    np.testing.assert_allclose(stub.calls[0][2], [[-3, -4, 0], [0, 0, -5], [0, 0, 0]], atol=1e-12)
    s50, s205 = math.sqrt(50.0), math.sqrt(205.0)
    np.testing.assert_allclose(
        stub.calls[1][2],
        [
            [3 - 15 / s50, 4 - 20 / s50, 25 / s50],
            [5.0, 0.0, 5.0],
            [-6 + 30 / s205, 0.0, -8 + 65 / s205],
        ],
        rtol=1e-12,
    )
    # Every child is scored from the joint's particle itself.
    for call in stub.calls:
        np.testing.assert_array_equal(call[3], points)


def test_child_lookahead_without_children_is_zero() -> None:
    stub = _StubLikelihood({})
    np.testing.assert_array_equal(ChildLookahead(2.0)(stub, "obs", np.zeros((2, 3)), ()), [0, 0])
    assert stub.calls == []


def _refine_fixture():
    particles = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 0.0, 0.0]])
    weights = np.array([0.2, 0.5, 0.3])
    scores = JointScores(np.zeros(3), np.ones(3, bool), np.zeros((3, 2)), None)
    return particles, weights, scores


def test_annealed_refinement_one_layer() -> None:
    """One layer, std 4, shrink 0.5: jitter scale 4 * 0.5 = 2. Resample (0.2, 0.5, 0.3) with
    u = 0.9: positions 0.3, 0.633, 0.967 against the cumulative (0.2, 0.7, 1.0) -> 1, 1, 2:
    (10, 0, 0), (10, 0, 0), (20, 0, 0). Noise (1, 0, 0), (0, -1, 0), (0, 0, 0.5) times 2:
    (12, 0, 0), (10, -2, 0), (20, 0, 1). The stub constraint adds (0, 0, 100); the stub score
    gives (log 1, log 3, -inf): weights (1/4, 3/4, 0), the new likelihoods alone (the old
    weights do not enter)."""
    particles, weights, scores = _refine_fixture()
    rng = _StubRng(u=0.9, normals=[[[1.0, 0, 0], [0, -1.0, 0], [0, 0, 0.5]]])
    seen: dict[str, list] = {"constrain": [], "score": []}

    def constrain(points):
        seen["constrain"].append(np.array(points))
        return points + [0.0, 0.0, 100.0]

    new_scores = JointScores(
        np.array([0.0, math.log(3.0), -np.inf]), np.ones(3, bool), np.zeros((3, 2)), None
    )

    def score(points):
        seen["score"].append(np.array(points))
        return new_scores

    out, got_scores, w = AnnealedRefinement(1, 0.5, 4.0)(
        particles, scores, weights, constrain, score, rng
    )
    np.testing.assert_array_equal(seen["constrain"][0], [[12, 0, 0], [10, -2, 0], [20, 0, 1]])
    np.testing.assert_array_equal(out, [[12, 0, 100], [10, -2, 100], [20, 0, 101]])
    np.testing.assert_array_equal(seen["score"][0], out)
    assert got_scores is new_scores
    np.testing.assert_allclose(w, [0.25, 0.75, 0.0], rtol=1e-12)
    assert rng.random_calls == 1 and rng.normal_shapes == [(3, 3)]


def test_annealed_refinement_two_layers_and_all_impossible() -> None:
    """Two layers, std 4, shrink 0.5: scales 2 then 1. Layer 1 as in the one-layer test but
    the stub score gives (-inf, -inf, -inf): uniform 1/3. Layer 2 resamples uniform weights
    with u = 0.9: positions 0.3, 0.633, 0.967 against (1/3, 2/3, 1) -> 0, 1, 2 (the layer-1
    cloud (12, 0, 0), (10, -2, 0), (20, 0, 1) in order), noise (0, 0, 1) each times 1:
    (12, 0, 1), (10, -2, 1), (20, 0, 2); identity constraint; scores (log 1, log 1, log 2):
    weights (1/4, 1/4, 1/2)."""
    particles, weights, scores = _refine_fixture()
    rng = _StubRng(u=0.9, normals=[[[1.0, 0, 0], [0, -1.0, 0], [0, 0, 0.5]], [[0, 0, 1.0]] * 3])
    layer_scores = [np.full(3, -np.inf), np.array([0.0, 0.0, LOG2])]
    seen = []

    def score(points):
        seen.append(np.array(points))
        return JointScores(layer_scores[len(seen) - 1], np.ones(3, bool), np.zeros((3, 2)), None)

    out, _, w = AnnealedRefinement(2, 0.5, 4.0)(particles, scores, weights, lambda p: p, score, rng)
    np.testing.assert_array_equal(seen[0], [[12, 0, 0], [10, -2, 0], [20, 0, 1]])
    np.testing.assert_array_equal(out, [[12, 0, 1], [10, -2, 1], [20, 0, 2]])
    np.testing.assert_allclose(w, [0.25, 0.25, 0.5], rtol=1e-12)
    assert rng.random_calls == 2


def test_annealed_refinement_all_impossible_is_uniform() -> None:
    """The only layer scores every particle zero: weights uniform 1/3 (not NaN)."""
    particles, weights, scores = _refine_fixture()
    impossible = JointScores(np.full(3, -np.inf), np.zeros(3, bool), np.zeros((3, 2)), None)
    _, got, w = AnnealedRefinement(1, 0.5, 4.0)(
        particles, scores, weights, lambda p: p, lambda p: impossible, _StubRng(u=0.5)
    )
    np.testing.assert_array_equal(w, [1 / 3] * 3)
    assert got is impossible


# ============================================================================ compose


def _arm() -> Skeleton:
    return Skeleton(("right_shoulder", "right_elbow", "right_wrist"), (-1, 0, 1))


def test_compose_paper_preset() -> None:
    """paper: Eqn 12 by plain least squares, Eqn 7 as written (no sphere push, no branch),
    no look-ahead, no refinement; std = sqrt(40) for joints and the root; ESS threshold 0.5;
    the root bound 150 mm on the given camera; the given likelihood."""
    camera, stub = clip_camera(), _StubLikelihood({})
    parts = compose(preset("paper"), camera, stub)
    assert type(parts.estimate) is WeightedMean
    assert parts.lookahead is None and parts.refine is None
    assert parts.predict.std == math.sqrt(40.0) and parts.predict.root_std == math.sqrt(40.0)
    speed = parts.predict.new_speed_model()
    assert type(speed) is LeastSquaresSpeed and speed.window == 10
    assert speed is not parts.predict.new_speed_model()  # one model per joint
    assert parts.likelihood is stub
    assert isinstance(parts.weigh, BayesWeighting)
    assert isinstance(parts.constrain, SphereConstraint)
    assert isinstance(parts.constrain_root, Unconstrained)
    assert parts.resample == ESSResampling(0.5)
    assert parts.bound_root.max_step == 150.0 and parts.bound_root.camera is camera
    assert set(parts.describe()) == {
        "predict", "root_flow", "constrain", "constrain_root", "likelihood", "weigh",
        "lookahead", "refine", "estimate", "follow_root", "bound_root", "resample",
    }  # fmt: skip
    assert parts.root_flow is None  # the paper's root is held, and has no image motion
    assert parts.follow_root is None


def test_compose_robust_preset() -> None:
    """robust: ridge Eqn 12 (window 10, ridge 5, cap 60 mm/frame), the mean on the depth
    branch then on the sphere, camera centre from the camera; std = sqrt(1600) = 40 and
    root_std = sqrt(40)."""
    camera = clip_camera()
    parts = compose(preset("robust"), camera, _StubLikelihood({}))
    assert type(parts.estimate) is OnSphere
    assert type(parts.estimate.inner) is DepthBranchMean
    np.testing.assert_allclose(parts.estimate.inner.camera_centre, [0.0, -2500.0, 1200.0])
    assert parts.estimate.inner.tie == 0.25
    speed = parts.predict.new_speed_model()
    assert type(speed) is RidgeSpeed
    assert (speed.window, speed.ridge, speed.max_speed) == (10, 5.0, 60.0)
    assert parts.predict.std == 40.0 and parts.predict.root_std == math.sqrt(40.0)
    assert parts.lookahead is None and parts.refine is None


def test_compose_optional_parts() -> None:
    """child_lookahead = 1 adds ChildLookahead(1.0); refine_layers = 2 adds
    AnnealedRefinement(2, shrink 0.5, the joints' std: 40 robust, sqrt(40) paper). Without
    the depth branch but on the sphere: OnSphere(WeightedMean)."""
    camera, stub = clip_camera(), _StubLikelihood({})
    parts = compose(preset("robust", child_lookahead=1.0), camera, stub)
    assert parts.lookahead == ChildLookahead(1.0)
    parts = compose(preset("robust", refine_layers=2), camera, stub)
    assert parts.refine == AnnealedRefinement(2, 0.5, 40.0)
    parts = compose(preset("paper", refine_layers=2, refine_shrink=0.25), camera, stub)
    assert parts.refine == AnnealedRefinement(2, 0.25, math.sqrt(40.0))
    parts = compose(preset("robust", depth_branch=False), camera, stub)
    assert type(parts.estimate) is OnSphere and type(parts.estimate.inner) is WeightedMean


def test_tracked_joints() -> None:
    """Top-down, roots only with track_root. Arm (-1, 0, 1): (1, 2) / (0, 1, 2).
    A 5-joint tree with parents (2, -1, 1, 2, 0): depths 1:0, 2:1, 0:2, 3:2, 4:3, so the
    order is 1, 2, 0, 3, 4; held root: (2, 0, 3, 4). A 5-joint forest (-1, 0, -1, 2, 2):
    roots 0, 2 at depth 0, then 1, 3, 4: (0, 2, 1, 3, 4) / (1, 3, 4)."""
    assert tracked_joints(_arm(), False) == (1, 2)
    assert tracked_joints(_arm(), True) == (0, 1, 2)
    tree = Skeleton(tuple("abcde"), (2, -1, 1, 2, 0))
    assert tracked_joints(tree, False) == (2, 0, 3, 4)
    assert tracked_joints(tree, True) == (1, 2, 0, 3, 4)
    forest = Skeleton(tuple("abcde"), (-1, 0, -1, 2, 2))
    assert tracked_joints(forest, False) == (1, 3, 4)
    assert tracked_joints(forest, True) == (0, 2, 1, 3, 4)


@pytest.mark.parametrize(
    ("n", "track_root", "count"),
    [(10, False, 100), (10, True, 1000), (7, True, 343), (1, True, 1)],
)
def test_check_combinations_exactly_at_the_limit(n, track_root, count) -> None:
    """N^K combinations, K = 2 (root held) or 3 on the arm: a limit of N^K passes and returns
    N^K; a limit of N^K - 1 (N^K is limit + 1) raises TrackingError."""
    config = preset("robust", particles=n, track_root=track_root)
    assert check_combinations(_arm(), config.replace(max_combinations=count)) == count
    if count > 1:
        with pytest.raises(TrackingError, match=rf"{n}\^{2 + track_root} = {count}"):
            check_combinations(_arm(), config.replace(max_combinations=count - 1))


# ============================================================================ a JCMMPF step by hand
#
# A 2-joint chain: the shoulder S = (0, 0, 1200) is the root, held (Eqn 13); the elbow is
# tracked on the sphere |x - S| = 500. paper preset (lsq speed, Eqn 7 as written), N = 3,
# sigma = 0 (no noise: predicted = previous particles + mu). The likelihood is a stub whose
# log-likelihoods per frame are chosen; the "image" handed to step() is the frame number.
# The elbow's particles start on the cloud a, b, c (offsets from S, all of length 500):
#   a = (300, 0, -400), b = (-300, 0, -400), c = (0, 0, -500) = the start pose's elbow.

_S = np.array([0.0, 0.0, 1200.0])
_A = np.array([300.0, 0.0, -400.0])
_B = np.array([-300.0, 0.0, -400.0])
_C = np.array([0.0, 0.0, -500.0])


def _chain_filter(table, *, wrist=None, u=0.9):
    """JCMMPF on the chain (with a wrist 300 below the elbow if ``wrist`` gives its cloud)."""
    if wrist is None:
        skeleton = Skeleton(("shoulder", "elbow"), (-1, 0))
        lengths = np.array([np.nan, 500.0])
        start = np.array([_S, _S + _C])
    else:
        skeleton = Skeleton(("shoulder", "elbow", "wrist"), (-1, 0, 1))
        lengths = np.array([np.nan, 500.0, 300.0])
        start = np.array([_S, _S + _C, _S + _C + [0.0, 0.0, -300.0]])
    camera = clip_camera()
    # The stub likelihood never reads an appearance.
    model = ArmModel(camera, skeleton, lengths, start, appearance=None)
    config = preset("paper", particles=3, sigma=0.0)
    stub = _StubLikelihood(table)
    tracker = JCMMPF(model, config, parts=compose(config, camera, stub))
    assert tracker.tracked == ((1,) if wrist is None else (1, 2))
    # The filter's per-joint state: the elbow's cloud (it starts on the start pose otherwise).
    tracker.particles[1] = _S + np.array([_A, _B, _C])
    if wrist is not None:
        tracker.particles[2] = np.asarray(wrist, dtype=np.float64)
    tracker.rng = _StubRng(u=u)
    return tracker, stub


def test_jcmmpf_three_frames_by_hand() -> None:
    """Frame 0 (start): the pose is given; weights 1/3 whatever the scores, estimate the start
    elbow S + c, ESS 3 >= 1.5, not resampled; mu = 0.
    Frame 1: mu = 0 (no speed yet, Eqn 11); L = (1, 1, 2) times the prior 1/3 ->
    (1/4, 1/4, 1/2); estimate S + (a + b + 2c) / 4 = S + (0, 0, -450);
    ESS = 1 / (1/16 + 1/16 + 1/4) = 8/3 >= 1.5: kept. The elbow moved v_1 = (0, 0, 50).
    Frame 2: mu = v_1 = (0, 0, 50) (Eqn 11, t = 2). Predicted a + mu = (300, 0, -350),
    |.| = sqrt(212500) = 50 sqrt(85), pushed to 500 (300, 0, -350) / (50 sqrt 85)
    = (3000, 0, -3500) / sqrt 85; b likewise (-3000, 0, -3500) / sqrt 85; c + mu =
    (0, 0, -450) -> (0, 0, -500). L = (16, 1, 1) times the kept (1/4, 1/4, 1/2) ->
    (4, 1/4, 1/2) / (19/4) = (16, 1, 2) / 19. Estimate S + (15/19 * 3000 / sqrt 85, 0,
    -17/19 * 3500 / sqrt 85 - 1000 / 19). ESS = 19^2 / (256 + 1 + 4) = 361/261 = 1.383 < 1.5:
    resampled. Systematic with u = 0.9: positions 0.3, 0.633, 0.967 against the cumulative
    (16/19, 17/19, 1) = (0.842, 0.895, 1) -> 0, 0, 2; weights then 1/3."""
    table = {
        (0, 1): [math.log(5.0), 0.0, -np.inf],
        (1, 1): [0.0, 0.0, LOG2],
        (2, 1): [math.log(16.0), 0.0, 0.0],
    }
    tracker, stub = _chain_filter(table)
    events = [tracker.step(f, f, time=f / 25.0) for f in range(3)]
    cloud = _S + np.array([_A, _B, _C])
    r85 = math.sqrt(85.0)

    for f, event in enumerate(events):
        assert event.frame == f and event.time == f / 25.0
        shoulder, elbow = event.joints
        # The held shoulder: no particles, at S, no sphere.
        assert shoulder.n_particles == 0 and not shoulder.bounded
        np.testing.assert_array_equal(shoulder.estimate, _S)
        np.testing.assert_array_equal(event.estimate[0], _S)
        # The elbow's sphere: around the shoulder's estimate, the bone length.
        np.testing.assert_array_equal(elbow.sphere_centre, _S)
        assert elbow.sphere_radius == 500.0
        assert elbow.fallback is False and elbow.bounded is False
        np.testing.assert_array_equal(event.estimate[1], elbow.estimate)
        assert not event.any_fallback and not event.any_bounded
    assert stub.observed == [0, 1, 2]
    assert [(c[0], c[1]) for c in stub.calls] == [(0, 1), (1, 1), (2, 1)]
    for *_, parent in stub.calls:
        np.testing.assert_array_equal(parent, _S)

    e0, e1, e2 = (event.joints[1] for event in events)
    np.testing.assert_array_equal(e0.speed, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(e0.particles, cloud, rtol=1e-12)
    np.testing.assert_array_equal(e0.weights, [1 / 3] * 3)
    np.testing.assert_array_equal(e0.log_likelihoods, [math.log(5.0), 0.0, -np.inf])
    np.testing.assert_array_equal(e0.estimate, _S + _C)
    assert e0.ess == pytest.approx(3.0, rel=1e-12) and e0.resampled is False

    np.testing.assert_array_equal(e1.speed, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(e1.particles, cloud, rtol=1e-12)
    np.testing.assert_allclose(e1.weights, [0.25, 0.25, 0.5], rtol=1e-12)
    np.testing.assert_allclose(e1.estimate, _S + [0.0, 0.0, -450.0], rtol=1e-12)
    assert e1.ess == pytest.approx(8 / 3, rel=1e-12) and e1.resampled is False

    np.testing.assert_allclose(e2.speed, [0.0, 0.0, 50.0], atol=1e-9)
    np.testing.assert_allclose(e2.particles_predicted, cloud + [0.0, 0.0, 50.0], atol=1e-9)
    pushed = _S + np.array(
        [[3000 / r85, 0.0, -3500 / r85], [-3000 / r85, 0.0, -3500 / r85], [0.0, 0.0, -500.0]]
    )
    np.testing.assert_allclose(e2.particles, pushed, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(e2.weights, [16 / 19, 1 / 19, 2 / 19], rtol=1e-12)
    expected = _S + [15 / 19 * 3000 / r85, 0.0, -17 / 19 * 3500 / r85 - 1000 / 19]
    np.testing.assert_allclose(e2.estimate, expected, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(events[2].estimate_px[1], e2.estimate_px)
    assert e2.ess == pytest.approx(361 / 261, rel=1e-12) and e2.resampled is True
    # What the filter carries to frame 3: the resampled cloud 0, 0, 2 with uniform weights.
    np.testing.assert_allclose(tracker.particles[1], pushed[[0, 0, 2]], rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(tracker.weights[1], [1 / 3] * 3)
    assert tracker.rng.random_calls == 1  # one systematic draw, at frame 2 only


def test_jcmmpf_fallback_by_hand() -> None:
    """Frame 1 scores every particle zero: the fallback. Weights kept from frame 0 (1/3),
    estimate the motion prediction of the last estimate on the sphere: S + c + mu (mu = 0)
    = S + (0, 0, -500); ESS 3, not resampled. The elbow did not move (v_1 = 0), so at frame 2
    mu = 0 and the cloud stays; L = (1, 3, 0) times the kept 1/3 -> (1/4, 3/4, 0); estimate
    S + (a + 3b) / 4 = S + (75 - 225, 0, -400) = S + (-150, 0, -400);
    ESS = 1 / (1/16 + 9/16) = 1.6 >= 1.5: kept."""
    table = {
        (0, 1): [0.0, 0.0, 0.0],
        (1, 1): [-np.inf, -np.inf, -np.inf],
        (2, 1): [0.0, math.log(3.0), -np.inf],
    }
    tracker, _ = _chain_filter(table)
    events = [tracker.step(f, f) for f in range(3)]
    e1, e2 = events[1].joints[1], events[2].joints[1]
    assert e1.fallback is True and events[1].any_fallback
    np.testing.assert_array_equal(e1.weights, [1 / 3] * 3)
    np.testing.assert_allclose(e1.estimate, _S + _C, rtol=1e-12)
    assert e1.ess == pytest.approx(3.0, rel=1e-12) and e1.resampled is False
    assert e2.fallback is False
    np.testing.assert_array_equal(e2.speed, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(e2.weights, [0.25, 0.75, 0.0], rtol=1e-12)
    np.testing.assert_allclose(e2.estimate, _S + [-150.0, 0.0, -400.0], rtol=1e-12)
    assert e2.ess == pytest.approx(1.6, rel=1e-12) and e2.resampled is False
    assert tracker.rng.random_calls == 0


def test_jcmmpf_child_sphere_is_the_parents_estimate_of_this_frame() -> None:
    """The arm: the wrist is visited after the elbow and its sphere (radius 300) is centred on
    the elbow's estimate of *this* frame (Eqn 10 with x_{F(i),t}). Frame 1: the elbow as in
    the three-frame test, E1 = S + (0, 0, -450). The wrist's cloud, offsets from the start
    elbow E0 = S + c: (0, 0, -300), (0, 0, 300), (0, -300, 0); from E1 they are (0, 0, -350),
    (0, 0, 250), (0, -300, -50) (|.| = sqrt(92500)), pushed to radius 300: (0, 0, -300),
    (0, 0, 300), 300 (0, -300, -50) / sqrt(92500). L = (1, 1, 1): weights 1/3; estimate
    E1 + (0, -30000, -5000) / sqrt(92500) (the mean; the two z offsets cancel)."""
    e0 = _S + _C
    wrist = e0 + np.array([[0.0, 0.0, -300.0], [0.0, 0.0, 300.0], [0.0, -300.0, 0.0]])
    table = {
        (0, 1): [0.0, 0.0, 0.0],
        (0, 2): [0.0, 0.0, 0.0],
        (1, 1): [0.0, 0.0, LOG2],
        (1, 2): [0.0, 0.0, 0.0],
    }
    tracker, stub = _chain_filter(table, wrist=wrist)
    tracker.step(0, 0)
    event = tracker.step(1, 1)
    e1 = _S + [0.0, 0.0, -450.0]
    np.testing.assert_allclose(event.joints[1].estimate, e1, rtol=1e-12)
    w = event.joints[2]
    np.testing.assert_allclose(w.sphere_centre, e1, rtol=1e-12)
    assert w.sphere_radius == 300.0
    r = math.sqrt(92500.0)
    np.testing.assert_allclose(
        w.particles,
        e1 + np.array([[0.0, 0.0, -300.0], [0.0, 0.0, 300.0], [0.0, -90000 / r, -15000 / r]]),
        rtol=1e-12,
        atol=1e-9,
    )
    np.testing.assert_allclose(w.weights, [1 / 3] * 3, rtol=1e-12)
    np.testing.assert_allclose(w.estimate, e1 + [0.0, -30000 / r, -5000 / r], rtol=1e-12)
    # The stub scored the wrist from the elbow's frame-1 estimate.
    observation, joint, _, parent = stub.calls[-1]
    assert (observation, joint) == (1, 2)
    np.testing.assert_allclose(parent, e1, rtol=1e-12)


# ============================================================================ read-only events


@pytest.fixture(scope="module")
def frontal_clip(tmp_path_factory):
    video, _ = synth.write_clip(
        tmp_path_factory.mktemp("frontal5"), frames=5, seed=0, motion="frontal"
    )
    return load_clip(video)


def _track_estimates(clip, config, observer=None, stop=3) -> np.ndarray:
    estimates = []
    for event, image in track(clip, config, stop=stop):
        if observer is not None:
            observer(event, image)
        estimates.append(event.estimate.copy())
    return np.array(estimates)


def _writes(event) -> list:
    """The writes an observer might try: into a tracked joint's particles and weights, the
    pose estimate, and the held shoulder's step (shared by every frame)."""

    def particles():
        event.joints[1].particles[0, 0] = 0.0

    def weights():
        event.joints[1].weights[0] = 1.0

    def estimate():
        event.estimate[2] += 100.0

    def held():
        event.joints[0].estimate[0] = 0.0

    return [particles, weights, estimate, held]


def test_event_arrays_are_read_only(frontal_clip) -> None:
    """Every write raises ValueError (3 frames x 4 writes); a run whose observer tries (and
    catches the error) gives bit-identical estimates to a run without it."""
    config = preset("robust", particles=20)
    failures = []

    def meddler(event, image):
        before = event.estimate.copy()
        for write in _writes(event):
            with pytest.raises(ValueError, match="read-only"):
                write()
            failures.append(write.__name__)
        np.testing.assert_array_equal(event.estimate, before)

    tried = _track_estimates(frontal_clip, config, meddler)
    plain = _track_estimates(frontal_clip, config)
    assert len(failures) == 3 * 4
    assert tried.shape == (3, 3, 3)
    np.testing.assert_array_equal(tried, plain)


def test_event_arrays_cannot_be_made_writeable_again(frontal_clip) -> None:
    """An event holds read-only views of frozen arrays: numpy refuses ``writeable = True`` on
    them, so not even a determined observer corrupts the next frame (before: adding 100 mm to
    each wrist estimate moved frames 2 and 3 by 9.0 and 21.7 mm)."""
    config = preset("robust", particles=20)

    refused = []

    def flipper(event, image):
        for array in (event.estimate, event.joints[2].particles, event.joints[2].weights):
            try:
                array.flags.writeable = True
            except ValueError:
                refused.append(True)
                continue
            array[...] += 100.0

    recorded = []

    def record(event, image):
        recorded.append(event.estimate.copy())  # before the flipper touched it
        flipper(event, image)

    _track_estimates(frontal_clip, config, record, stop=4)
    plain = _track_estimates(frontal_clip, config, stop=4)
    np.testing.assert_array_equal(np.array(recorded), plain)
    assert len(refused) == 3 * 4


# ============================================================================ tracked root


@pytest.fixture(scope="module")
def paper_tracked_root(tmp_path_factory):
    """preset paper with the root tracked, N = 50, on a 40-frame frontal clip."""
    video, _ = synth.write_clip(
        tmp_path_factory.mktemp("frontal40"), frames=40, seed=0, motion="frontal"
    )
    clip = load_clip(video)
    events = [event for event, _ in track(clip, preset("paper", track_root=True, particles=50))]
    return clip, events


def test_paper_tracked_root_stays_finite_and_bounded(paper_tracked_root) -> None:
    """Before RootStepBound the paper's unbounded Eqn 12 fit ran the root to 1e50 mm; cutting
    a long step to 150 mm still let it walk off at the bound (8.4 m deep in 40 frames). Now an
    implausible step is not taken: measured max |coordinate| 1947 mm, the bound acting on
    frames 8 and 24 only, every root step under 150 mm, and the bounded frames not moving."""
    clip, events = paper_tracked_root
    assert len(events) == 40
    estimates = np.array([event.estimate for event in events])
    assert np.isfinite(estimates).all()
    assert np.abs(estimates).max() < 3_000.0
    steps = np.linalg.norm(np.diff(estimates[:, 0], axis=0), axis=1)
    assert steps.max() <= 150.0
    bounded = [event.frame for event in events if event.any_bounded]
    assert 1 <= len(bounded) <= 6
    assert all(not step.bounded for event in events for step in event.joints[1:])
    for f in bounded:
        assert events[f].joints[0].bounded and steps[f - 1] == 0.0


def test_paper_tracked_root_stays_within_the_scene(paper_tracked_root) -> None:
    """The paper preset still does not track a root (a patch cannot see depth; measured:
    shoulder 328 mm mean, 536 mm max from the truth), but it no longer runs away."""
    clip, events = paper_tracked_root
    estimates = np.array([event.estimate for event in events])
    error = np.linalg.norm(estimates[:, 0] - clip.ground_truth[: len(events), 0], axis=1)
    assert error.max() < 800.0
