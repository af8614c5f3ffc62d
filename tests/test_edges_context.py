"""The edge cue (edges along a limb's borders) and the root's context (the rectangle above a
tracked root), solved on drawn images: exact orientation bins of step edges, the alignment
table, a limb lying on a drawn bar against one crossing it, the scene's up from cameras of
known rotation, and a root whose context is learnt at frame 0 scoring lower inside a body.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from jcmm_viz.camera import Camera
from jcmm_viz.cues import EDGE_ORIENTATIONS, LazyEdgeBins, edge_alignment, edge_bins
from jcmm_viz.filters import scene_up
from jcmm_viz.likelihood import AppearanceModel, ColourBinner
from jcmm_viz.scoring import ROOT_CONTEXT_MM, RectangleLikelihood

NO_EDGE = EDGE_ORIENTATIONS


def _step(vertical: bool) -> np.ndarray:
    image = np.zeros((20, 20, 3), np.uint8)
    if vertical:
        image[:, 10:] = 255
    else:
        image[10:, :] = 255
    return image


def test_a_vertical_step_has_gradients_along_x_bin_0() -> None:
    bins = edge_bins(_step(vertical=True), 60.0)
    counts = np.bincount(bins.ravel(), minlength=EDGE_ORIENTATIONS + 1)
    assert counts[0] == 40 and counts[NO_EDGE] == 360  # two columns of 20 edge pixels
    assert set(np.unique(bins[:, 9:11])) == {0} and set(np.unique(bins[:, :8])) == {NO_EDGE}


def test_a_horizontal_step_is_bin_half_way_round() -> None:
    bins = edge_bins(_step(vertical=False), 60.0)
    counts = np.bincount(bins.ravel(), minlength=EDGE_ORIENTATIONS + 1)
    assert counts[EDGE_ORIENTATIONS // 2] == 40 and counts[NO_EDGE] == 360


def test_a_dark_to_bright_and_a_bright_to_dark_edge_share_a_bin() -> None:
    # Undirected: the gradient's sign does not matter.
    assert np.array_equal(edge_bins(_step(True), 60.0), edge_bins(255 - _step(True), 60.0))


def test_the_threshold_is_on_the_sobel_magnitude() -> None:
    image = np.zeros((20, 20, 3), np.uint8)
    image[:, 10:] = 20  # a step of 20 grey levels: Sobel 3x3 gives 4 * 20 = 80
    assert (edge_bins(image, 80.0) != NO_EDGE).sum() == 40
    assert (edge_bins(image, 80.5) != NO_EDGE).sum() == 0


def test_edge_alignment_is_the_cosine_to_the_normal() -> None:
    normals = np.array([[1.0, 0.0], [0.0, 1.0], [math.sqrt(0.5), math.sqrt(0.5)]])
    table = edge_alignment(normals)
    assert table.shape == (3, EDGE_ORIENTATIONS + 1)
    assert np.all(table[:, NO_EDGE] == 0.0)
    np.testing.assert_allclose(table[0, 0], 1.0)  # gradient along x, normal along x
    np.testing.assert_allclose(table[0, EDGE_ORIENTATIONS // 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(table[1, EDGE_ORIENTATIONS // 2], 1.0)
    np.testing.assert_allclose(table[2, EDGE_ORIENTATIONS // 4], 1.0)  # 45 degrees
    np.testing.assert_allclose(table[2, 0], math.sqrt(0.5))


def _appearance(image: np.ndarray, pixels: np.ndarray) -> AppearanceModel:
    """The robust colour model (hsv, log-odds, 10 px) of a shoulder-elbow-wrist drawing."""
    binner = ColourBinner("hsv", 8, (12, 4), 4)
    return AppearanceModel.from_frame(
        image, pixels, (-1, 0, 1), binner=binner, arm_height=10.0, likelihood_lambda=0.03,
        end_cap=False, end_cap_length=8.0, end_cap_weight=20.0, score="log_odds",
    )  # fmt: skip


def _bar_scene():
    """A grey bar 12 px thick along x at v = 100 on a dark image, seen by a camera looking
    down +z: world (x, y) mm at z = 1000 maps to (u, v) = (x + 160, y + 120)."""
    image = np.full((240, 320, 3), 30, np.uint8)
    image[94:107, 40:280] = 200
    K = np.array([[1000.0, 0.0, 160.0], [0.0, 1000.0, 120.0], [0.0, 0.0, 1.0]])
    camera = Camera(K, np.eye(3), np.zeros(3), (320, 240))
    pixels = np.array([[-100.0, -20.0], [0.0, -20.0], [100.0, -20.0]]) + [160.0, 120.0]
    pose = np.column_stack([pixels - [160.0, 120.0], np.full(3, 1000.0)])
    appearance = _appearance(image, pixels)
    return image, camera, appearance, pose


def test_a_limb_along_a_bar_sees_its_borders_and_one_across_it_does_not() -> None:
    image, camera, appearance, pose = _bar_scene()
    pose[:, 1] = -20.0  # the bar's axis, v = 100
    likelihood = RectangleLikelihood(camera, appearance, edge_weight=1.0, edge_threshold=60.0)
    observation = likelihood.observe(image)
    along = pose[2][None]  # the wrist along the bar, from the elbow at (160, 100)
    across = np.array([[0.0, 80.0, 1000.0]])  # the wrist straight down, across the bar
    scores = likelihood.score(observation, 2, np.vstack([along, across]), pose[1])
    edges = scores.components["edges"]
    # Along: two borders of ~100 px each hold an edge parallel to the limb.
    assert edges[0] > 100.0, edges
    # Across: the strips cross the bar's borders only where they pass them (a few px).
    assert edges[1] < 0.2 * edges[0], edges
    np.testing.assert_allclose(
        scores.components["edges"] + scores.components["colour"], scores.log_likelihoods
    )
    # Weight 0: no edges computed, no component, the plain observation.
    plain = RectangleLikelihood(camera, appearance)
    assert "edges" not in plain.score(plain.observe(image), 2, along, pose[1]).components


def test_lazy_edge_bins_are_the_whole_frames_where_they_are_asked_for() -> None:
    rng = np.random.default_rng(3)
    image = cv2.GaussianBlur((rng.random((150, 203, 3)) * 255).astype(np.uint8), (5, 5), 1.5)
    whole = edge_bins(image, 20.0)
    assert 0 < (whole != NO_EDGE).sum() < whole.size  # some edges, not all
    lazy = LazyEdgeBins(image, 20.0)
    assert lazy.shape == (150, 203)
    assert (lazy.bins == NO_EDGE).all()  # nothing worked out before it is asked for
    windows = [(-5.0, -9.0, 10.0, 3.0), (140.0, 60.0, 260.0, 170.0), (70.0, 70.0, 75.0, 75.0)]
    for x0, y0, x1, y1 in windows:  # a corner, past the far border, one pixel's tile
        bins = lazy.covering(x0, y0, x1, y1)
        xs = slice(max(0, int(x0)), min(203, int(x1) + 1))
        ys = slice(max(0, int(y0)), min(150, int(y1) + 1))
        np.testing.assert_array_equal(bins[ys, xs], whole[ys, xs])  # the Sobel border too
    done = lazy.bins.copy()
    for window in [(np.nan, 0.0, 5.0, 5.0), (300.0, 10.0, 400.0, 20.0), (10.0, -40.0, 20.0, -2.0)]:
        lazy.covering(*window)  # not finite, or off the frame: nothing more worked out
    np.testing.assert_array_equal(lazy.bins, done)
    lazy.covering(0.0, 0.0, 202.0, 149.0)
    np.testing.assert_array_equal(lazy.bins, whole)


def test_a_limbs_edge_scores_are_the_same_bits_as_from_the_whole_frames_bins(monkeypatch):
    import jcmm_viz.scoring as scoring

    image, camera, appearance, pose = _bar_scene()
    rng = np.random.default_rng(5)
    wrists = pose[2] + rng.normal(0.0, 40.0, size=(64, 3)) * [1, 1, 0]
    likelihood = RectangleLikelihood(camera, appearance, edge_weight=1.0, edge_threshold=60.0)
    lazy = likelihood.score(likelihood.observe(image), 2, wrists, pose[1]).components["edges"]

    class WholeFrame:
        def __init__(self, bgr, threshold):
            self.bins = edge_bins(bgr, threshold)

        def covering(self, *window):
            return self.bins

    monkeypatch.setattr(scoring, "LazyEdgeBins", WholeFrame)
    whole = likelihood.score(likelihood.observe(image), 2, wrists, pose[1]).components["edges"]
    assert (whole > 0).sum() > 10
    np.testing.assert_array_equal(lazy, whole)


def test_scene_up_is_the_mean_of_the_cameras_up() -> None:
    K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
    # A camera looking along +y of a z-up world: its image-down (+y_cam) is world -z.
    level = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    cam = Camera(K, level, np.zeros(3), (640, 480))
    np.testing.assert_allclose(scene_up([cam]), [0.0, 0.0, 1.0])
    # Two cameras tilted down by 30 degrees from opposite sides: their tilts cancel.
    tilts = []
    for sign in (1.0, -1.0):
        a = math.radians(30.0)
        tilt = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
        turn = np.diag([sign, sign, 1.0])  # the second turned half-way round the up axis
        tilts.append(Camera(K, tilt @ level @ turn, np.zeros(3), (640, 480)))
    up = scene_up(tilts)
    np.testing.assert_allclose(up, [0.0, 0.0, 1.0], atol=1e-12)


def test_a_roots_context_is_learnt_and_scores_lower_inside_a_body() -> None:
    # A body (bright block) below the shoulder line, background above: the shoulder at its
    # top edge; the context rectangle above it sees background at frame 0.
    image = np.full((240, 320, 3), 30, np.uint8)
    image[100:240, 60:260] = (120, 160, 210)
    K = np.array([[1000.0, 0.0, 160.0], [0.0, 1000.0, 120.0], [0.0, 0.0, 1.0]])
    camera = Camera(K, np.eye(3), np.zeros(3), (320, 240))
    up = np.array([0.0, -1.0, 0.0])  # image up is world -y for this camera
    shoulder = np.array([0.0, -15.0, 1000.0])  # v = 105, just inside the body's top
    pose = np.array([shoulder, shoulder + [0.0, 60.0, 0.0], shoulder + [0.0, 110.0, 0.0]])
    pixels = camera.project(pose)[0]
    appearance = _appearance(image, pixels)
    lo, hi = ROOT_CONTEXT_MM
    a, b = (camera.project(shoulder + d * up)[0] for d in (lo, hi))
    appearance = appearance.with_context(image, {0: (a, b)})
    assert set(appearance.context_odds) == {0}
    likelihood = RectangleLikelihood(camera, appearance, up, context_weight=1.0)
    deeper = shoulder + [0.0, 90.0, 0.0]  # 90 mm down, inside the body: skin above it
    scores = likelihood.score(likelihood.observe(image), 0, np.vstack([shoulder, deeper]), None)
    context = scores.components["context"]
    assert context[0] > 0.0 > context[1], context
    assert scores.log_likelihoods[0] > scores.log_likelihoods[1]


def test_no_context_without_an_up_or_a_weight() -> None:
    image, camera, appearance, pose = _bar_scene()
    for likelihood in (
        RectangleLikelihood(camera, appearance),
        RectangleLikelihood(camera, appearance, np.array([0.0, -1.0, 0.0]), context_weight=0.0),
    ):
        scores = likelihood.score(likelihood.observe(image), 0, pose[:1], None)
        assert "context" not in scores.components


@pytest.mark.parametrize("threshold", [30.0, 60.0])
def test_edge_bins_of_a_real_looking_frame_are_deterministic(threshold) -> None:
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur(rng.integers(0, 256, (60, 80, 3), dtype=np.uint8), (5, 5), 0)
    first = edge_bins(image, threshold)
    assert first.dtype == np.int64 and first.shape == (60, 80)
    assert np.array_equal(first, edge_bins(image.copy(), threshold))
    assert first.min() >= 0 and first.max() <= NO_EDGE
