"""The root's image motion (jcmm_viz.flow and parts.RootFlow): a region's motion in one view
against known shifts and turns, the foreground window, the 3D step from the views' motions,
the part on synthetic views, and how a filter uses the step (its prediction, its event)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from jcmm_viz.camera import Camera
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.cues import Background, ForegroundBinner
from jcmm_viz.filters import JCMMPF, SPF, ArmModel
from jcmm_viz.flow import MIN_TRACKS, RegionMotion, region_motion, step_from_motions
from jcmm_viz.likelihood import ColourBinner
from jcmm_viz.parts import FollowImageMotion, Prediction, RootFlow, RootMotion, compose
from jcmm_viz.scoring import ViewFrame

SIZE = (320, 240)  # the level's width, height


def texture(seed: int = 0, size: tuple[int, int] = SIZE) -> np.ndarray:
    """Blurred noise: corners everywhere, smooth enough for Lucas-Kanade (BGR uint8)."""
    rng = np.random.default_rng(seed)
    noise = rng.integers(0, 256, (size[1], size[0], 3)).astype(np.uint8)
    return cv2.GaussianBlur(noise, (0, 0), 2.0)


def moved(image: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``image`` warped by the 2x3 ``matrix`` (a pixel at p goes to ``A p + b``)."""
    height, width = image.shape[:2]
    return cv2.warpAffine(
        image, matrix, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )


def shift(dx: float, dy: float) -> np.ndarray:
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])


# ----------------------------------------------------------------------------- one view


def test_a_shifted_region_moves_by_the_shift() -> None:
    before = texture()
    after = moved(before, shift(3.25, -2.5))
    motion = region_motion(before, after, np.array([160.0, 120.0]), 30.0)
    assert motion.found and len(motion.starts) >= MIN_TRACKS
    np.testing.assert_allclose(motion.shift, [3.25, -2.5], atol=0.05)
    np.testing.assert_allclose(
        motion.ends - motion.starts, [[3.25, -2.5]] * len(motion.starts), atol=0.3
    )
    # the tracks start inside the disc
    assert (np.linalg.norm(motion.starts - [160.0, 120.0], axis=1) <= 30.5).all()


def test_a_turning_region_gives_its_centres_motion_not_its_corners_average() -> None:
    """Turned 4 degrees about (40, 120), the disc's centre (160, 120) moves by
    R (120, 0) - (120, 0) = (120 (cos 4 - 1), 120 sin 4) = (-0.292, 8.371); its corners
    average the motion over the disc, which is the same only on average."""
    before = texture(1)
    turn = cv2.getRotationMatrix2D((40.0, 120.0), -4.0, 1.0)  # OpenCV: positive is clockwise
    after = moved(before, turn)
    centre = np.array([160.0, 120.0])
    expected = turn[:, :2] @ centre + turn[:, 2] - centre
    np.testing.assert_allclose(expected, [-0.292, 8.371], atol=1e-3)
    motion = region_motion(before, after, centre, 30.0)
    np.testing.assert_allclose(motion.shift, expected, atol=0.1)


def moving_square() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(before, after, square)``: a textured square that moves by (4, 0) px over a static
    textured background, and where it is in ``before`` (bool)."""
    background = texture(2)
    body = texture(3)
    square = np.zeros(background.shape[:2], bool)
    square[60:180, 100:220] = True
    before = background.copy()
    before[square] = body[square]
    after = background.copy()
    square_after = np.roll(square, 4, axis=1)
    after[square_after] = moved(body, shift(4.0, 0.0))[square_after]
    return before, after, square


def test_only_the_foreground_is_followed() -> None:
    """A textured square moves by (4, 0) over a static textured background: the foreground
    test keeps its corners only (their whole window inside it), so the region moves with it;
    without the test most of the disc is the static background, and the region stays."""
    before, after, square = moving_square()

    def foreground(window):
        x0, y0, x1, y1 = window
        return square[y0:y1, x0:x1]

    centre = np.array([92.0, 120.0])  # left of the square: a third of the disc is on it
    with_test = region_motion(before, after, centre, 45.0, foreground=foreground)
    np.testing.assert_allclose(with_test.shift, [4.0, 0.0], atol=0.1)
    assert square[
        np.rint(with_test.starts[:, 1]).astype(int), np.rint(with_test.starts[:, 0]).astype(int)
    ].all()
    without = region_motion(before, after, centre, 45.0)
    np.testing.assert_allclose(without.shift, [0.0, 0.0], atol=0.1)


def test_where_the_foreground_finds_no_body_the_moving_tracks_say_where_it_went() -> None:
    """The same square, but the foreground (a background learnt with the body's ghost in it)
    says nothing in the disc is the body: with ``moving_px`` the disc's tracks are taken
    without the test, and those that moved (the square's, not the static background's) give
    its motion. Without ``moving_px`` there is no motion, as before."""
    before, after, square = moving_square()

    def ghost(window):
        x0, y0, x1, y1 = window
        return np.zeros((y1 - y0, x1 - x0), bool)

    centre = np.array([92.0, 120.0])
    assert not region_motion(before, after, centre, 45.0, foreground=ghost).found
    found = region_motion(before, after, centre, 45.0, foreground=ghost, moving_px=1.0)
    np.testing.assert_allclose(found.shift, [4.0, 0.0], atol=0.1)
    assert len(found.starts) >= MIN_TRACKS
    assert (np.linalg.norm(found.ends - found.starts, axis=1) >= 1.0).all()

    # where the foreground does find the body, moving_px changes nothing
    def body_only(window):
        x0, y0, x1, y1 = window
        return square[y0:y1, x0:x1]

    a = region_motion(before, after, centre, 45.0, foreground=body_only)
    b = region_motion(before, after, centre, 45.0, foreground=body_only, moving_px=1.0)
    assert a.shift.tobytes() == b.shift.tobytes() and a.starts.tobytes() == b.starts.tobytes()
    # a still region: nothing moved, so nothing is found rather than a static background's 0
    assert not region_motion(before, before, centre, 45.0, foreground=ghost, moving_px=1.0).found
    with pytest.raises(ValueError, match="moving_px"):
        region_motion(before, after, centre, 45.0, moving_px=-1.0)


def test_no_motion_without_corners_or_outside_the_image() -> None:
    flat = np.full((SIZE[1], SIZE[0], 3), 128, np.uint8)
    none = region_motion(flat, flat, np.array([160.0, 120.0]), 30.0)
    assert not none.found and np.isnan(none.shift).all() and none.starts.shape == (0, 2)
    image = texture()
    assert not region_motion(image, image, np.array([-500.0, 120.0]), 30.0).found
    assert not region_motion(image, image, np.array([np.nan, 120.0]), 30.0).found
    assert not region_motion(image, image, np.array([160.0, 120.0]), 0.0).found
    nobody = region_motion(
        image,
        image,
        np.array([160.0, 120.0]),
        30.0,
        foreground=lambda w: np.zeros((w[3] - w[1], w[2] - w[0]), bool),
    )
    assert not nobody.found
    with pytest.raises(ValueError, match="frames of two sizes"):
        region_motion(image, image[:100], np.array([160.0, 120.0]), 30.0)
    with pytest.raises(ValueError, match=r"centre must be \(2,\)"):
        region_motion(image, image, np.array([1.0, 2.0, 3.0]), 30.0)


def test_the_same_frames_give_the_same_bits() -> None:
    before = texture(4)
    after = moved(before, shift(1.5, 2.0))
    a = region_motion(before, after, np.array([150.0, 110.0]), 35.0)
    b = region_motion(before.copy(), after.copy(), np.array([150.0, 110.0]), 35.0)
    np.testing.assert_array_equal(a.shift, b.shift)
    np.testing.assert_array_equal(a.ends, b.ends)


# ----------------------------------------------------------------------------- the 3D step


def _cameras() -> list[Camera]:
    K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])
    target = np.array([0.0, 0.0, 1300.0])
    eyes = ([0.0, -3000.0, 1400.0], [2500.0, -1500.0, 1500.0], [-2600.0, -1200.0, 1300.0])
    return [Camera.look_at(eye, target, [0.0, 0.0, 1.0], K, (640, 480)) for eye in eyes]


def test_two_views_give_the_whole_step() -> None:
    root = np.array([30.0, 20.0, 1350.0])
    step = np.array([12.0, -7.0, 5.0])
    cams = _cameras()[:2]
    jacobians = [c.projection_jacobian(root) for c in cams]
    shifts = [j @ step for j in jacobians]
    np.testing.assert_allclose(step_from_motions(jacobians, shifts), step, atol=1e-9)
    # three views with one view's motion 1 px off: the least-squares step is near
    three = _cameras()
    jacobians = [c.projection_jacobian(root) for c in three]
    shifts = [j @ step for j in jacobians]
    shifts[2] = shifts[2] + [1.0, 0.0]
    assert np.linalg.norm(step_from_motions(jacobians, shifts) - step) < 5.0


def test_one_view_gives_the_step_across_its_ray() -> None:
    cam = _cameras()[0]
    root = np.array([30.0, 20.0, 1350.0])
    step = np.array([12.0, -7.0, 5.0])
    jacobian = cam.projection_jacobian(root)
    got = step_from_motions([jacobian], [jacobian @ step])
    np.testing.assert_allclose(jacobian @ got, jacobian @ step, atol=1e-9)  # the same motion
    ray = root - cam.centre_world
    ray /= np.linalg.norm(ray)
    # least norm: nothing along the null direction of J (the ray, up to the projection's
    # curvature over a step)
    null = np.linalg.svd(jacobian)[2][-1]
    assert abs(got @ null) < 1e-9 and abs(null @ ray) > 0.999


def test_no_view_no_step() -> None:
    assert np.isnan(step_from_motions([], [])).all()
    nan = np.full((2, 3), np.nan)
    assert np.isnan(step_from_motions([nan], [[1.0, 2.0]])).all()
    with pytest.raises(ValueError, match="2 jacobians for 1 shifts"):
        step_from_motions([np.eye(2, 3)] * 2, [[1.0, 2.0]])


# ----------------------------------------------------------------------------- the part


def _views(root, step, scale=0.5, foreground=None):
    """Each camera's level frames before and after the root's region moved as ``step`` would
    move it (a translation by ``J step`` at the level, the region being small)."""
    before, after = [], []
    for v, cam in enumerate(_cameras()):
        image = texture(10 + v)
        level_motion = scale * (cam.projection_jacobian(root) @ step)
        before.append(ViewFrame(cam, scale, image, foreground))
        after.append(ViewFrame(cam, scale, moved(image, shift(*level_motion)), foreground))
    return before, after


def test_root_flow_finds_the_step_from_every_view() -> None:
    root = np.array([0.0, 0.0, 1300.0])
    step = np.array([10.0, -6.0, 4.0])
    before, after = _views(root, step)
    motion = RootFlow(radius=150.0)(before, after, root)
    assert isinstance(motion, RootMotion) and motion.found
    assert np.linalg.norm(motion.step - step) < 1.0
    assert len(motion.views) == 3 and all(m.found for m in motion.views)
    for cam, m in zip(_cameras(), motion.views, strict=True):
        # full-resolution pixels: the tracks start around the root's own pixel
        uv = cam.project(root)[0]
        assert np.linalg.norm(np.median(m.starts, axis=0) - uv) < 60.0
        np.testing.assert_allclose(m.shift, cam.projection_jacobian(root) @ step, atol=0.3)


def test_root_flow_reads_moving_px_in_full_resolution_pixels() -> None:
    """Every view's foreground finds no body (a ghost in the background): no step, unless
    ``moving_px`` lets the moving tracks speak. Its pixels are full resolution's, the
    frames a level at half of it: a threshold of 0.8 of the smallest motion keeps every
    view's tracks (it is 0.4 of it at the level), one of 1.2 of the largest keeps none."""
    root = np.array([0.0, 0.0, 1300.0])
    step = np.array([10.0, -6.0, 4.0])
    ghost = lambda window: np.zeros((window[3] - window[1], window[2] - window[0]), bool)  # noqa: E731
    before, after = _views(root, step, scale=0.5, foreground=ghost)
    full = [np.linalg.norm(cam.projection_jacobian(root) @ step) for cam in _cameras()]
    assert not RootFlow(radius=150.0)(before, after, root).found
    motion = RootFlow(radius=150.0, moving_px=0.8 * min(full))(before, after, root)
    assert motion.found and all(m.found for m in motion.views)
    assert np.linalg.norm(motion.step - step) < 1.0
    assert not RootFlow(radius=150.0, moving_px=1.2 * max(full))(before, after, root).found


def test_root_flow_without_enough_views_has_no_step() -> None:
    root = np.array([0.0, 0.0, 1300.0])
    before, after = _views(root, np.array([5.0, 0.0, 0.0]))
    flat = [f._replace(level=np.full_like(f.level, 90)) for f in before]
    motion = RootFlow(radius=150.0, min_views=2)(flat, flat, root)
    assert not motion.found and not any(m.found for m in motion.views)
    unseen = np.array([0.0, 0.0, -1e5])  # far below the floor: out of every image
    motion = RootFlow(radius=150.0)(before, after, unseen)
    assert not motion.found and len(motion.views) == 3
    assert not any(m.found for m in motion.views)


def test_the_foreground_test_is_the_binners_own() -> None:
    rng = np.random.default_rng(7)
    background = rng.integers(0, 256, (40, 50, 3)).astype(np.uint8)
    known = rng.random((40, 50)) > 0.2
    frame = background.copy()
    frame[10:30, 5:25] = rng.integers(0, 256, (20, 20, 3)).astype(np.uint8)
    binner = ForegroundBinner(ColourBinner("rgb", 4), Background(background, known), 12)
    whole = binner.foreground(frame)
    # by hand: not known, or some channel farther than the threshold from the background
    diff = np.abs(frame.astype(np.int16) - background.astype(np.int16)).max(axis=2)
    np.testing.assert_array_equal(whole, ~known | (diff > 12))
    np.testing.assert_array_equal(binner.foreground_in(frame, (3, 7, 41, 33)), whole[7:33, 3:41])
    np.testing.assert_array_equal(binner.foreground_in(frame, (0, 0, 50, 40)), whole)
    assert binner.foreground_in(frame, (4, 4, 4, 9)).shape == (5, 0)
    with pytest.raises(ValueError, match="is not inside the 50x40 image"):
        binner.foreground_in(frame, (-1, 0, 10, 10))


# ----------------------------------------------------------------------------- the filter


class _FixedFlow:
    """A RootFlow whose step is chosen; records the roots it was asked about."""

    def __init__(self, step):
        self.step = np.asarray(step, np.float64)
        self.asked: list[np.ndarray] = []

    def __call__(self, previous, current, root):
        self.asked.append(np.array(root))
        track = np.array([[10.0, 20.0]] * MIN_TRACKS)
        view = RegionMotion(np.array([1.0, 2.0]), track, track + [1.0, 2.0])
        return RootMotion(self.step, (view,))


def test_a_filter_predicts_a_root_around_its_image_motion_step(make_clip) -> None:
    clip = load_clip(make_clip(4, name="moving").video)
    config = preset("robust", particles=50, track_root=True, root_flow_sigma=0.0)
    frames = list(clip.frames(0, 4))
    model = ArmModel.build(
        clip.camera, clip.skeleton, frames[0][1], clip.ground_truth_at(0), config
    )
    parts = compose(config, model.cameras, model.likelihood())
    assert isinstance(parts.root_flow, RootFlow) and parts.root_flow.radius == 150.0
    stub = _FixedFlow([5.0, -3.0, 2.0])
    tracker = JCMMPF(model, config, parts=dataclasses.replace(parts, root_flow=stub))
    first = tracker.step(0, frames[0][1])
    assert not first.joints[0].predicted_from_image and stub.asked == []
    previous = first.joints[0].estimate.copy()
    held = tracker.particles[0].copy()
    event = tracker.step(1, frames[1][1])
    root = event.joints[0]
    np.testing.assert_array_equal(stub.asked[0], previous)
    # std 0: every particle moved by exactly the step
    np.testing.assert_allclose(root.particles_predicted, held + [5.0, -3.0, 2.0], atol=1e-12)
    np.testing.assert_array_equal(root.speed, [5.0, -3.0, 2.0])
    assert root.predicted_from_image and list(root.image_motion) == [0]
    assert root.image_motion[0].shape == (MIN_TRACKS, 2, 2)
    assert not event.joints[1].predicted_from_image  # children keep Eqn 11-12


def _tracked_with_step(make_clip, filter_class, step, **changes):
    """Two frames of a tracked root whose image motion is ``step``: (start event, event)."""
    clip = load_clip(make_clip(3, name="moving").video)
    config = preset("robust", particles=12, track_root=True, root_follow_flow=True)
    config = config.replace(**changes)
    frames = list(clip.frames(0, 2))
    model = ArmModel.build(
        clip.camera, clip.skeleton, frames[0][1], clip.ground_truth_at(0), config
    )
    parts = compose(config, model.cameras, model.likelihood())
    tracker = filter_class(
        model, config, parts=dataclasses.replace(parts, root_flow=_FixedFlow(step))
    )
    return tracker.step(0, frames[0][1]), tracker.step(1, frames[1][1])


@pytest.mark.parametrize("filter_class", [JCMMPF, SPF])
def test_a_root_follows_its_image_motion_step(make_clip, filter_class) -> None:
    """The root's estimate is its last one plus the measured step, exactly; its cloud, spread
    by the prediction's noise and weighed by the likelihood, is moved to centre on it."""
    first, event = _tracked_with_step(make_clip, filter_class, [5.0, -3.0, 2.0])
    root = event.joints[0]
    np.testing.assert_allclose(
        root.estimate, first.joints[0].estimate + [5.0, -3.0, 2.0], rtol=0, atol=1e-9
    )
    if filter_class is JCMMPF:  # SPF's events show the marginal view of its combinations
        centre = np.average(root.particles, axis=0, weights=root.weights)
        np.testing.assert_allclose(centre, root.estimate, rtol=0, atol=1e-9)
    assert np.ptp(root.particles, axis=0).min() > 1.0  # a cloud, not a point


@pytest.mark.parametrize("filter_class", [JCMMPF, SPF])
def test_a_root_with_follow_off_is_its_clouds_weighted_mean(make_clip, filter_class) -> None:
    first, event = _tracked_with_step(
        make_clip, filter_class, [5.0, -3.0, 2.0], root_follow_flow=False
    )
    moved = event.joints[0].estimate - first.joints[0].estimate
    assert np.linalg.norm(moved - [5.0, -3.0, 2.0]) > 0.1  # the noise and weights count
    if filter_class is JCMMPF:
        root = event.joints[0]
        centre = np.average(root.particles, axis=0, weights=root.weights)
        np.testing.assert_allclose(centre, root.estimate, rtol=0, atol=1e-9)


def test_without_a_step_a_root_is_its_clouds_weighted_mean(make_clip) -> None:
    first, event = _tracked_with_step(make_clip, JCMMPF, [np.nan] * 3)
    root = event.joints[0]
    assert not root.predicted_from_image
    centre = np.average(root.particles, axis=0, weights=root.weights)
    np.testing.assert_allclose(centre, root.estimate, rtol=0, atol=1e-9)


def test_follow_image_motion_moves_the_cloud_onto_the_step() -> None:
    cloud = np.array([[0.0, 0.0, 0.0], [2.0, 4.0, 6.0]])
    estimate, moved = FollowImageMotion()(
        cloud, np.array([1.0, 2.0, 3.0]), np.array([10.0, 10.0, 10.0]), np.array([1.0, 0, -1])
    )
    np.testing.assert_array_equal(estimate, [11.0, 10.0, 9.0])
    np.testing.assert_array_equal(moved, [[10.0, 8.0, 6.0], [12.0, 12.0, 12.0]])


def test_follow_is_composed_with_a_tracked_roots_image_motion_only() -> None:
    """robust: a root tracked because it moves follows its image motion; a still root
    tracked on purpose does not (its children's look-ahead holds it better), unless asked."""
    cams = _cameras()
    moving = preset("robust").for_clip(root_moves=True)
    assert (
        moving.root_follow_flow and compose(moving, cams, None).follow_root == FollowImageMotion()
    )
    assert compose(preset("robust"), cams, None).follow_root is None  # the root is held
    still = preset("robust", track_root=True).for_clip(root_moves=False)
    assert compose(still, cams, None).follow_root is None
    asked = preset("robust", track_root=True, root_follow_flow=True)
    assert compose(asked, cams, None).follow_root == FollowImageMotion()
    no = preset("robust", moving_root_follow_flow=False).for_clip(root_moves=True)
    assert not no.root_follow_flow and compose(no, cams, None).follow_root is None
    assert compose(moving.replace(root_flow=False), cams, None).follow_root is None
    paper = preset("paper", track_moving_root=True).for_clip(root_moves=True)
    assert paper.track_root and compose(paper, cams, None).follow_root is None


def test_without_a_step_the_speed_model_predicts(make_clip) -> None:
    clip = load_clip(make_clip(3, name="moving").video)
    config = preset("robust", particles=20, track_root=True)
    frames = list(clip.frames(0, 3))
    model = ArmModel.build(
        clip.camera, clip.skeleton, frames[0][1], clip.ground_truth_at(0), config
    )
    parts = compose(config, model.cameras, model.likelihood())
    stub = _FixedFlow([np.nan] * 3)  # no view saw the region move
    tracker = JCMMPF(model, config, parts=dataclasses.replace(parts, root_flow=stub))
    for index, image in frames:
        event = tracker.step(index, image)
    assert len(stub.asked) == 2 and not event.joints[0].predicted_from_image
    assert event.joints[0].image_motion == {}


def test_the_paper_preset_and_an_untracked_root_have_no_root_flow(make_clip) -> None:
    cams = _cameras()
    assert compose(preset("paper", track_root=True), cams, None).root_flow is None
    assert compose(preset("robust"), cams, None).root_flow is None  # the root is held
    assert compose(preset("robust", root_flow=False, track_root=True), cams, None).root_flow is None
    moving = compose(preset("robust").for_clip(root_moves=True), cams, None)
    assert moving.root_flow == RootFlow(150.0, moving_px=2.0)


def test_prediction_uses_the_flow_std_for_a_root_predicted_from_the_image() -> None:
    class Ones:
        def standard_normal(self, shape):
            return np.ones(shape)

    predict = Prediction(std=2.0, root_std=5.0, new_speed_model=lambda: None, flow_std=0.5)
    start = np.zeros((2, 3))
    np.testing.assert_array_equal(
        predict(start, np.zeros(3), root=True, rng=Ones(), flow=True), 0.5
    )
    np.testing.assert_array_equal(predict(start, np.zeros(3), root=True, rng=Ones()), 5.0)
    np.testing.assert_array_equal(
        predict(start, np.zeros(3), root=False, rng=Ones(), flow=True), 2.0
    )
