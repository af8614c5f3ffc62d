"""Several calibrated views: the likelihood summed over the views that see a particle, each
view's own frame-0 appearance, the parts a multi-view model composes, and the driver."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest

from jcmm_viz import synth
from jcmm_viz.camera import Camera
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.filters import ArmModel
from jcmm_viz.parts import DepthBranchMean, OnSphere, WeightedMean, compose
from jcmm_viz.pipeline import track
from jcmm_viz.scoring import MultiViewLikelihood, RectangleLikelihood


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    video, _ = synth.write_clip(tmp_path_factory.mktemp("mv"), frames=8, seed=3, motion="frontal")
    return load_clip(video)


def _behind(camera: Camera) -> Camera:
    """The same camera turned round: it sees nothing of the scene in front of the first."""
    flip = np.diag([-1.0, 1.0, -1.0])
    return Camera(camera.K, flip @ camera.R, flip @ camera.t, camera.image_size, camera.dist)


def _models(clip, cameras, images):
    # One ArmHeight whatever the number of views, so that the views' scores compare.
    config = preset("robust", particles=30, arm_height=10.0, multi_view_arm_height=10.0)
    return ArmModel.build(cameras, clip.skeleton, images, clip.ground_truth_at(0), config), config


def test_one_view_model_scores_with_the_plain_rectangle_likelihood(clip) -> None:
    image = next(clip.frames(0, 1))[1]
    model, _ = _models(clip, clip.camera, image)
    assert model.other_views == () and model.cameras == (clip.camera,)
    assert type(model.likelihood()) is RectangleLikelihood


def test_two_identical_views_sum_to_twice_one_view(clip) -> None:
    image = next(clip.frames(0, 1))[1]
    single, _ = _models(clip, clip.camera, image)
    double, _ = _models(clip, [clip.camera, clip.camera], [image, image])
    assert len(double.other_views) == 1
    one, two = single.likelihood(), double.likelihood()
    assert isinstance(two, MultiViewLikelihood)
    rng = np.random.default_rng(0)
    elbow = clip.ground_truth_at(0)[1] + rng.normal(0, 40, (50, 3))
    elbow[:5] += [0.0, 0.0, 5000.0]  # far above the image: no view sees them
    shoulder = clip.ground_truth_at(0)[0]
    a = one.score(one.observe(image), 1, elbow, shoulder)
    b = two.score(two.observe((image, image)), 1, elbow, shoulder)
    seen = a.visible & np.isfinite(a.log_likelihoods)
    assert seen[5:].all() and not seen[:5].any()
    np.testing.assert_array_equal(b.log_likelihoods[seen], 2.0 * a.log_likelihoods[seen])
    assert np.all(b.log_likelihoods[~seen] == -np.inf)
    np.testing.assert_array_equal(b.visible, seen)
    np.testing.assert_array_equal(b.projected, a.projected)  # drawn in the first view


def test_a_view_that_cannot_see_abstains_instead_of_vetoing(clip) -> None:
    image = next(clip.frames(0, 1))[1]
    single, _ = _models(clip, clip.camera, image)
    one = single.likelihood()
    # A second view whose camera looks away: at frame 0 it could not learn an appearance, so
    # borrow the first view's and only swap the camera it projects with.
    blind = RectangleLikelihood(_behind(clip.camera), single.appearance)
    two = MultiViewLikelihood((one, blind))
    points = clip.ground_truth_at(0)[2] + np.random.default_rng(1).normal(0, 30, (40, 3))
    parent = clip.ground_truth_at(0)[1]
    a = one.score(one.observe(image), 2, points, parent)
    b = two.score(two.observe((image, image)), 2, points, parent)
    assert not blind.score(blind.observe(image), 2, points, parent).visible.any()
    np.testing.assert_array_equal(b.log_likelihoods, a.log_likelihoods)


def _four_views(clip, trim: int):
    image = next(clip.frames(0, 1))[1]
    model, _ = _models(clip, [clip.camera] * 4, [image] * 4)
    model = dataclasses.replace(model, trim=trim)
    shifted = np.roll(image, 12, axis=1)  # the fourth view's frame is off by 12 px
    return model.likelihood(), (image, image, image, shifted)


def _elbows(clip, n: int = 60, seed: int = 5):
    return clip.ground_truth_at(0)[1] + np.random.default_rng(seed).normal(0, 30, (n, 3))


def test_a_views_worst_view_is_outvoted_per_particle(clip) -> None:
    likelihood, images = _four_views(clip, trim=1)
    assert likelihood.trim == 1
    points, shoulder = _elbows(clip), clip.ground_truth_at(0)[0]
    scores = likelihood.score(likelihood.observe(images), 1, points, shoulder)
    alone = np.stack([
        view.score(view.observe(image), 1, points, shoulder).log_likelihoods
        for view, image in zip(likelihood.views, images, strict=True)
    ])  # fmt: skip
    assert np.isfinite(alone).all()
    worst = np.argmin(alone, axis=0)  # argmin: the lowest index first on a tie, as trimmed
    assert set(worst) >= {0, 3}  # the shifted view is the worst for some particles, not all
    kept = np.ones_like(alone, bool)
    kept[worst, np.arange(len(points))] = False
    expected = np.zeros(len(points))
    for v in range(4):  # summed in view order, as the likelihood does
        expected += np.where(kept[v], alone[v], 0.0)
    np.testing.assert_array_equal(scores.log_likelihoods, expected)
    # The outvoted view abstains: its components are 0 for that particle, and they still sum.
    for v, name in enumerate(likelihood.names):
        colour = scores.components[f"{name}/colour"]
        assert np.all(colour[~kept[v]] == 0.0)
    total = sum(scores.components.values())
    np.testing.assert_allclose(total, scores.log_likelihoods, rtol=1e-12, atol=1e-9)
    untrimmed, _ = _four_views(clip, trim=0)
    plain = untrimmed.score(untrimmed.observe(images), 1, points, shoulder).log_likelihoods
    np.testing.assert_array_equal(plain, _summed(alone))


def _summed(alone: np.ndarray) -> np.ndarray:
    total = np.zeros(alone.shape[1])
    for row in alone:
        total += row
    return total


def test_three_views_always_count(clip) -> None:
    """Three views (or four, one of them blind) trim nothing: a particle keeps every view
    that sees it until at least three would be left."""
    image = next(clip.frames(0, 1))[1]
    model, _ = _models(clip, [clip.camera] * 3, [image] * 3)
    three = dataclasses.replace(model, trim=1).likelihood()
    points, shoulder = _elbows(clip), clip.ground_truth_at(0)[0]
    one = three.views[0].score(three.views[0].observe(image), 1, points, shoulder)
    got = three.score(three.observe((image,) * 3), 1, points, shoulder).log_likelihoods
    np.testing.assert_array_equal(got, _summed(np.stack([one.log_likelihoods] * 3)))
    likelihood, _ = _four_views(clip, trim=1)
    blind = RectangleLikelihood(_behind(clip.camera), likelihood.views[0].appearance)
    four = MultiViewLikelihood((*likelihood.views[:3], blind), trim=1)
    seen = four.score(four.observe((image,) * 4), 1, points, shoulder).log_likelihoods
    np.testing.assert_array_equal(seen, got)
    with pytest.raises(ValueError, match="trim must be >= 0"):
        MultiViewLikelihood(likelihood.views, trim=-1)


def test_the_observation_needs_one_image_per_view(clip) -> None:
    image = next(clip.frames(0, 1))[1]
    model, _ = _models(clip, [clip.camera, clip.camera], [image, image])
    with pytest.raises(ValueError, match="1 images for 2 views"):
        model.likelihood().observe((image,))
    with pytest.raises(ValueError, match="2 cameras but 1 reference images"):
        ArmModel.build(
            [clip.camera, clip.camera],
            clip.skeleton,
            [image],
            clip.ground_truth_at(0),
            preset("robust"),
        )


def test_each_view_must_see_the_arm_at_frame_zero(clip) -> None:
    from jcmm_viz.errors import TrackingError

    image = next(clip.frames(0, 1))[1]
    with pytest.raises(TrackingError, match="view 2: a frame-0 joint is behind the camera"):
        _models(clip, [clip.camera, _behind(clip.camera)], [image, image])
    # The views learn in parallel; the first view in order that cannot is the one named.
    behind = _behind(clip.camera)
    for _ in range(3):
        with pytest.raises(TrackingError, match="view 2: a frame-0 joint is behind the camera"):
            _models(clip, [clip.camera, behind, behind, behind], [image] * 4)


def test_several_views_compose_no_depth_branch(clip) -> None:
    config = preset("robust")
    one = compose(config, clip.camera, None)
    assert isinstance(one.estimate, OnSphere) and isinstance(one.estimate.inner, DepthBranchMean)
    two = compose(config, [clip.camera, _behind(clip.camera)], None)
    assert isinstance(two.estimate, OnSphere) and isinstance(two.estimate.inner, WeightedMean)
    assert (
        two.bound_root.other_cameras == (_behind(clip.camera),)
        or len(two.bound_root.other_cameras) == 1
    )


@dataclass
class _View:
    name: str
    camera: Camera
    background_path: None = None


class _TwoViewClip:
    """The rendered clip seen twice through the same camera: the driver's multi-view path
    (``views``, ``view_frames``) without a multi-view reader."""

    def __init__(self, clip):
        self._clip = clip
        self.views = (_View("C1", clip.camera), _View("C2", clip.camera))
        self.camera, self.skeleton, self.fps = clip.camera, clip.skeleton, clip.fps
        self.frame_count = clip.frame_count
        self.ground_truth_at = clip.ground_truth_at
        self.ground_truth = clip.ground_truth

    def view_frames(self, start=0, stop=None, *, read_ahead=0):
        for index, image in self._clip.frames(start, stop):
            yield index, (image, image.copy())


def test_the_driver_tracks_a_multi_view_clip(clip) -> None:
    config = preset("robust", particles=30)
    events = [(e, images) for e, images in track(_TwoViewClip(clip), config)]
    assert len(events) == clip.frame_count
    first, images = events[0]
    assert isinstance(images, tuple) and len(images) == 2
    estimates = np.array([e.estimate for e, _ in events])
    assert np.isfinite(estimates).all()
    # Ground truth joined by the driver, pixels in the first view.
    np.testing.assert_array_equal(events[3][0].ground_truth, clip.ground_truth_at(3))
    # Two copies of one camera see no depth, and with several views the estimator keeps no
    # depth branch, so the 3D error says little (39-198 mm over seeds 0-7 here); in the image
    # the wrist stays on the arm: 2.7-4.2 px over those seeds.
    pixels = [np.linalg.norm(e.estimate_px[2] - e.ground_truth_px[2]) for e, _ in events[1:]]
    assert np.mean(pixels) < 10.0
    again = np.array([e.estimate for e, _ in track(_TwoViewClip(clip), config)])
    assert again.tobytes() == estimates.tobytes()


def test_several_views_compose_the_childrens_lookahead(clip) -> None:
    from jcmm_viz.parts import ChildLookahead

    two = [clip.camera, _behind(clip.camera)]
    assert compose(preset("robust"), clip.camera, None).lookahead is None
    assert compose(preset("robust"), two, None).lookahead == ChildLookahead(2.0)
    assert compose(preset("paper"), two, None).lookahead is None
    custom = preset("robust", child_lookahead=0.5, multi_view_lookahead=2.0)
    assert compose(custom, clip.camera, None).lookahead == ChildLookahead(0.5)
    assert compose(custom, two, None).lookahead == ChildLookahead(2.0)


def test_several_views_score_rectangles_of_the_multi_view_arm_height(clip) -> None:
    image = next(clip.frames(0, 1))[1]
    config = preset("robust", arm_height=10.0, multi_view_arm_height=20.0)
    pose = clip.ground_truth_at(0)
    one = ArmModel.build(clip.camera, clip.skeleton, image, pose, config)
    two = ArmModel.build([clip.camera] * 2, clip.skeleton, [image] * 2, pose, config)
    assert one.appearance.arm_height == 10.0
    assert two.appearance.arm_height == 20.0 and two.other_views[0][1].arm_height == 20.0
    assert config.arm_height_for(1) == 10.0 and config.arm_height_for(3) == 20.0


# --------------------------------------------------------------------------------------------
# A body that moves (synth's body="lunge"): the moving-root machinery on exact ground truth


@pytest.fixture(scope="module")
def lunge(tmp_path_factory):
    _, sidecar = synth.write_clip(
        tmp_path_factory.mktemp("lunge"), frames=30, seed=0, motion="frontal", views=2,
        body="lunge",
    )  # fmt: skip
    return load_clip(sidecar)


def _errors(clip, views: int) -> dict[str, float]:
    from jcmm_viz.pipeline import run

    chosen = clip.with_views([v.name for v in clip.views[:views]])
    summary = run(chosen, preset("robust", particles=100, seed=0)).metrics.summary()
    return {joint: summary[joint].mean_3d for joint in summary}


def test_a_lunging_body_is_followed_by_two_views_and_not_in_depth_by_one(lunge) -> None:
    from jcmm_viz.pipeline import applied_changes

    reach = np.linalg.norm(lunge.ground_truth[:, 0] - lunge.ground_truth[0, 0], axis=1).max()
    assert reach > 200.0
    changes = applied_changes(preset("robust"), lunge)
    assert changes["track_root"] is True and "moves more than" in changes["reason"]
    two, one = _errors(lunge, 2), _errors(lunge, 1)
    # Measured (seed 0): shoulder 21.4 / elbow 19.1 / wrist 28.1 mm with two views; one view
    # 115.5 / 109.6 / 98.3, its shoulder carried along its ray.
    assert two["right_shoulder"] < 35.0 and two["right_wrist"] < 45.0, two
    assert one["right_shoulder"] > 2.0 * two["right_shoulder"], (one, two)


def _estimates(clip, config) -> np.ndarray:
    return np.array([[step.estimate for step in event.joints] for event, _ in track(clip, config)])


def _frame_0_only(clip, name: str):
    """``clip`` again, its ground truth cut to frame 0 (what a user's own footage has)."""
    import json

    data = json.loads(clip.sidecar_path.read_text())
    data["ground_truth"] = data["ground_truth"][:1]
    path = clip.sidecar_path.with_name(name)
    path.write_text(json.dumps(data))
    return load_clip(path)


def test_with_frame_0s_ground_truth_alone_the_images_say_the_body_moves(lunge, tmp_path) -> None:
    # The ground truth past frame 0 is read for one thing, whether the body moves; without
    # it the images say so, and the run is the same bits as with it.
    from jcmm_viz import pipeline
    from jcmm_viz.pipeline import applied_changes, body_moves, clip_config, seen_moving

    started = _frame_0_only(lunge, "first_only.json")
    robust = preset("robust", particles=40, seed=1)
    assert pipeline.motion_unknown(started) and not pipeline.motion_unknown(lunge)
    assert body_moves(robust, started, decide=False) is None  # not looked at yet
    moving, share = seen_moving(started, robust)
    assert moving and share > pipeline.SEEN_MOVING_SHARE, share
    assert clip_config(robust, started).track_root
    reason = applied_changes(robust, started)["reason"]
    assert reason.startswith("the images show the body moving (") and "shoulder region" in reason
    np.testing.assert_array_equal(_estimates(started, robust), _estimates(lunge, robust))
    # A body that stays put is in the clip's median: its region is background, the root held.
    _, sidecar = synth.write_clip(tmp_path / "still", frames=30, seed=0, motion="frontal", views=2)
    still = _frame_0_only(load_clip(sidecar), "still_first_only.json")
    moving, share = seen_moving(still, robust)
    assert not moving and share < 0.2, share
    assert not clip_config(robust, still).track_root
    # --root-motion says otherwise whatever the images show.
    forced = robust.replace(root_motion="moving")
    assert body_moves(forced, still) and clip_config(forced, still).track_root
    assert applied_changes(forced, still)["reason"] == "root_motion is 'moving'"
    held = robust.replace(root_motion="still")
    assert not body_moves(held, lunge) and not clip_config(held, lunge).track_root


def test_tracking_a_clip_the_images_judge_decodes_it_for_one_background_pass(
    lunge, monkeypatch
) -> None:
    # pipeline.track, called without backgrounds on frame 0's ground truth alone: the pass
    # that learns the backgrounds is the one that judges the body, not a second one.
    from jcmm_viz import pipeline

    started = _frame_0_only(lunge, "one_pass.json")
    passes = []
    real_pass = pipeline.background_pass

    def counted(clip, config, **kwargs):
        passes.append(clip)
        return real_pass(clip, config, **kwargs)

    monkeypatch.setattr(pipeline, "background_pass", counted)
    robust = preset("robust", particles=20, seed=1)
    events = [event for event, _ in pipeline.track(started, robust, stop=4)]
    assert passes == [started]
    assert [step.n_particles for step in events[-1].joints][0] == 20  # the root is tracked
    assert pipeline.seen_moving(started, robust, decide=False)[0]
