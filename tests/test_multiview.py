"""Several calibrated views: the likelihood summed over the views that see a particle, each
view's own frame-0 appearance, the parts a multi-view model composes, and the driver."""

from __future__ import annotations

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
    config = preset("robust", particles=30, multi_view_arm_height=10.0)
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
    wrist = np.linalg.norm(estimates[1:, 2] - clip.ground_truth[1 : len(events), 2], axis=1)
    assert wrist.mean() < 150.0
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
