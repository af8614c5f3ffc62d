"""The log-likelihood components: what each cue (and view, and the children's look-ahead)
gave a particle, summing to its log-likelihood; carried by the events, recorded per particle
and read back from the recording."""

from __future__ import annotations

import dataclasses
import json
import types

import cv2
import numpy as np
import pytest
import rerun as rr

from jcmm_viz import synth
from jcmm_viz.camera import Camera
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.cues import ForegroundBinner, learn_background
from jcmm_viz.filters import ArmModel
from jcmm_viz.likelihood import AppearanceModel, ColourBinner
from jcmm_viz.pipeline import learn_backgrounds, run, track
from jcmm_viz.recording import Recorder
from jcmm_viz.rrd import open_recording
from jcmm_viz.scoring import MultiViewLikelihood, RectangleLikelihood

FRAMES = 8
N = 24


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    video, _ = synth.write_clip(
        tmp_path_factory.mktemp("one"), frames=FRAMES, seed=3, motion="frontal"
    )
    return load_clip(video)


@pytest.fixture(scope="module")
def clip2(tmp_path_factory):
    """Two views, each with a background image given (its frames' median): the rendered body
    stands still, so without one nothing would be learnt and there would be no foreground."""
    _, sidecar = synth.write_clip(
        tmp_path_factory.mktemp("two"), frames=FRAMES, seed=3, motion="frontal", views=2
    )
    plain = load_clip(sidecar)
    data = json.loads(sidecar.read_text())
    for v, view in enumerate(data["views"]):
        frames = [image for _, image in plain.sampled_frames(v, range(plain.frame_count))]
        name = f"background_{view['name']}.png"
        cv2.imwrite(str(sidecar.parent / name), learn_background(frames, 25.0).image)
        view["background"] = name
    sidecar.write_text(json.dumps(data))
    return load_clip(sidecar)


def _sums_to_total(components, total) -> None:
    scored = np.isfinite(total)
    assert scored.any()
    summed = sum(components.values())
    np.testing.assert_allclose(summed[scored], total[scored], rtol=1e-12, atol=1e-12)
    for part in components.values():  # a particle that scored zero has no parts
        assert part.dtype == np.float64 and part.shape == total.shape
        assert np.all(part[~scored] == 0.0)


def _particles(clip, joint: int, n: int = 60, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    points = clip.ground_truth_at(0)[joint] + rng.normal(0, 60, (n, 3))
    points[:4] += [0.0, 0.0, 8000.0]  # far out of the image: not scored
    return points


# ----------------------------------------------------------------------------- one view


def _appearance(clip, image, *, score, foreground, end_cap=False):
    pixels = clip.camera.project(clip.ground_truth_at(0))[0]
    binner = ColourBinner("hsv", 8, (12, 4), 4)
    if foreground:
        frames = [img for _, img in clip.frames(0, clip.frame_count)]
        binner = ForegroundBinner(binner, learn_background(frames, 25.0), 25.0)
    return AppearanceModel.from_frame(
        image,
        pixels,
        clip.skeleton.parents,
        binner=binner,
        arm_height=10.0,
        likelihood_lambda=0.03 if score == "log_odds" else 20.0,
        end_cap=end_cap,
        end_cap_length=8.0,
        end_cap_weight=2.0,
        score=score,
    )


@pytest.mark.parametrize(
    ("score", "foreground", "end_cap", "names"),
    [
        ("log_odds", True, False, ["colour", "foreground"]),
        ("log_odds", False, False, ["colour"]),
        ("log_odds", True, True, ["colour", "foreground", "end_cap"]),
        ("bhattacharyya", False, False, ["colour"]),
        ("bhattacharyya", False, True, ["colour", "end_cap"]),
    ],
)
def test_one_view_components_sum_to_the_log_likelihood(clip, score, foreground, end_cap, names):
    image = next(clip.frames(0, 1))[1]
    appearance = _appearance(clip, image, score=score, foreground=foreground, end_cap=end_cap)
    likelihood = RectangleLikelihood(clip.camera, appearance)
    observation = likelihood.observe(image)
    gt = clip.ground_truth_at(0)
    for joint, parent in ((0, None), (1, gt[0]), (2, gt[1])):
        points = _particles(clip, joint)
        scores = likelihood.score(observation, joint, points, parent)
        root_names = [n for n in names if n != "end_cap"] if parent is None else names
        assert list(scores.components) == root_names
        _sums_to_total(scores.components, scores.log_likelihoods)
        # the total is what log_likelihood gives, bit for bit
        level = likelihood.camera.project(points)[0]
        alone = appearance.log_likelihood(
            observation.bins,
            joint,
            level if parent is None else likelihood.camera.project(parent)[0],
            level,
            scores.visible,
            root=parent is None,
        )
        np.testing.assert_array_equal(alone, scores.log_likelihoods)


def test_foreground_is_the_background_bins_evidence(clip) -> None:
    """By hand: the foreground part is lambda * hist[bg] * log_odds[bg] / height, the colour
    part the same sum over every other bin."""
    from jcmm_viz.likelihood import rect_histograms

    image = next(clip.frames(0, 1))[1]
    appearance = _appearance(clip, image, score="log_odds", foreground=True)
    bins = appearance.frame_bins(image)
    gt_px = clip.camera.project(clip.ground_truth_at(0))[0]
    a = np.repeat(gt_px[1][None], 3, axis=0)
    b = gt_px[2] + np.array([[0.0, 0.0], [4.0, -3.0], [-6.0, 2.0]])
    total, parts = appearance.log_likelihood_parts(bins, 2, a, b, np.ones(3, bool))
    offset = appearance.end_offsets[2]
    d = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    hist = rect_histograms(bins, appearance.binner.n_bins, a, b + d * offset, 10.0)
    odds = appearance.log_odds[2]
    bg = appearance.binner.background_bin
    assert bg == appearance.binner.n_bins - 1
    np.testing.assert_allclose(parts["foreground"], 0.03 * hist[:, bg] * odds[bg] / 10.0)
    np.testing.assert_allclose(parts["colour"], 0.03 * (hist[:, :bg] @ odds[:bg]) / 10.0)
    np.testing.assert_allclose(parts["colour"] + parts["foreground"], total)


# ----------------------------------------------------------------------------- several views


def test_two_views_prefix_their_components_with_the_view_names(clip2) -> None:
    """Every view's cues, prefixed with its name (the still root is held: no particles)."""
    assert [v.name for v in clip2.views] == ["C1", "C2"]
    config = preset(
        "robust", particles=N, child_lookahead=0.0, multi_view_lookahead=0.0, root_context=1.0
    )
    for event, _ in track(clip2, config, stop=3):
        for step in event.joints:
            if not step.n_particles:
                assert dict(step.log_likelihood_components) == {}
                continue
            parts = step.log_likelihood_components
            cues = (
                ["colour", "context", "foreground"] if step.parent < 0 else ["colour", "foreground"]
            )
            assert sorted(parts) == [f"{view}/{cue}" for view in ("C1", "C2") for cue in cues]
            _sums_to_total(dict(parts), step.log_likelihoods)


def test_a_view_that_abstains_contributes_nothing_to_the_components(clip2) -> None:
    images = next(clip2.view_frames(0, 1))[1]
    config = preset("robust", particles=N)
    model = ArmModel.build(
        [v.camera for v in clip2.views], clip2.skeleton, images, clip2.ground_truth_at(0),
        config, backgrounds=learn_backgrounds(clip2, config), view_names=("front", "side"),
    )  # fmt: skip
    likelihood = model.likelihood()
    assert isinstance(likelihood, MultiViewLikelihood) and likelihood.names == ("front", "side")
    gt = clip2.ground_truth_at(0)
    points = _particles(clip2, 2, seed=4)
    scores = likelihood.score(likelihood.observe(images), 2, points, gt[1])
    assert sorted(scores.components) == [
        "front/colour", "front/foreground", "side/colour", "side/foreground",
    ]  # fmt: skip
    _sums_to_total(scores.components, scores.log_likelihoods)
    # each view's parts are what that view alone gave, 0 where it did not see the particle
    for name, view, image in zip(likelihood.names, likelihood.views, images, strict=True):
        alone = view.score(view.observe(image), 2, points, gt[1])
        seen = alone.visible & np.isfinite(alone.log_likelihoods)
        for cue, part in alone.components.items():
            mine = scores.components[f"{name}/{cue}"]
            np.testing.assert_array_equal(mine[seen], part[seen])
            assert np.all(mine[~seen] == 0.0)
    # a view that sees none of them (its camera turned round) gives 0 to every part
    cam = clip2.views[0].camera
    flip = np.diag([-1.0, 1.0, -1.0])
    away = Camera(cam.K, flip @ cam.R, flip @ cam.t, cam.image_size, cam.dist)
    first = likelihood.views[0]
    own = dataclasses.replace(first.appearance)  # its own bin cache
    blind = MultiViewLikelihood((first, RectangleLikelihood(away, own)), ("front", "away"))
    scores = blind.score(blind.observe((images[0], images[0])), 2, points, gt[1])
    alone = first.score(first.observe(images[0]), 2, points, gt[1])
    np.testing.assert_array_equal(scores.log_likelihoods, alone.log_likelihoods)
    for cue, part in alone.components.items():
        np.testing.assert_array_equal(scores.components[f"front/{cue}"], part)
        assert np.all(scores.components[f"away/{cue}"] == 0.0)
    # the default names, and names that do not fit
    assert MultiViewLikelihood(likelihood.views).names == ("C1", "C2")
    with pytest.raises(ValueError, match="distinct names"):
        MultiViewLikelihood(likelihood.views, ("C1", "C1"))


# ----------------------------------------------------------------------------- the filters


def test_the_lookahead_is_a_component(clip2) -> None:
    config = preset("robust", particles=N)  # two views: the children's look-ahead is on
    assert config.multi_view_lookahead > 0
    seen = {}
    for event, _ in track(clip2, config, stop=4):
        for step in event.joints:
            if step.n_particles:
                seen.setdefault(step.name, []).append(set(step.log_likelihood_components))
                _sums_to_total(dict(step.log_likelihood_components), step.log_likelihoods)
    # the elbow has a child, scored ahead from frame 1 on (at the start frame it is not)
    assert "lookahead" not in seen["right_elbow"][0]
    assert all("lookahead" in names for names in seen["right_elbow"][1:])
    assert all("lookahead" not in names for names in seen["right_wrist"])


@pytest.mark.parametrize(
    "overrides",
    [{"refine_layers": 2}, {"algorithm": "spf", "particles": 8}, {"preset": "paper"}],
    ids=["refined", "spf", "paper"],
)
def test_every_filter_fills_components_that_sum(clip, overrides) -> None:
    overrides = dict(overrides)
    config = preset(overrides.pop("preset", "robust"), **{"particles": N, **overrides})
    for event, _ in track(clip, config, stop=4):
        for step in event.joints:
            if step.n_particles:
                assert step.log_likelihood_components
                _sums_to_total(dict(step.log_likelihood_components), step.log_likelihoods)


def test_event_components_are_read_only(clip) -> None:
    event, _ = next(iter(track(clip, preset("robust", particles=N), stop=1)))
    parts = event.joints[2].log_likelihood_components
    assert isinstance(parts, types.MappingProxyType)
    with pytest.raises(TypeError):
        parts["colour"] = np.zeros(N)  # type: ignore[index]
    with pytest.raises(ValueError, match="read-only"):
        parts["colour"][0] = 1.0


def test_components_change_nothing_the_tracker_does(clip) -> None:
    """Observation only: the log-likelihoods are those of AppearanceModel.log_likelihood, as
    before the components (the pinned run hashes of test_bench.py check whole runs)."""
    config = preset("robust", particles=N)
    events = [e for e, _ in track(clip, config, stop=4)]
    again = [e for e, _ in track(clip, config, stop=4)]
    for a, b in zip(events, again, strict=True):
        np.testing.assert_array_equal(a.estimate, b.estimate)


# ----------------------------------------------------------------------------- the recording


@pytest.fixture(scope="module")
def recorded(clip2, tmp_path_factory):
    config = preset("robust", particles=N, seed=5)
    path = tmp_path_factory.mktemp("rec") / "components.rrd"
    seen = {}
    rr.set_strict_mode(True)
    with Recorder(path, clip2, config, video=False, command=["jcmm-viz", "x"]) as recorder:
        result = run(clip2, config, observers=[recorder, lambda e, _: seen.__setitem__(e.frame, e)])
        recorder.finish(result)
    return open_recording(path), seen


def test_components_read_back_per_particle(recorded) -> None:
    recording, events = recorded
    at = 5
    for step in events[at].joints:
        if not step.n_particles:
            assert recording.components("", step.name, at) == {}
            continue
        back = recording.components("", step.name, at)
        assert set(back) == set(step.log_likelihood_components)
        assert "C2/colour" in back and (step.name != "right_elbow" or "lookahead" in back)
        for name, values in back.items():
            assert values.shape == (N,)
            np.testing.assert_allclose(
                values, step.log_likelihood_components[name], rtol=1e-6, atol=1e-6
            )
            assert np.any(values != 0.0)  # real values, not a placeholder


def test_the_start_frame_records_a_missing_component_as_zero(recorded) -> None:
    recording, events = recorded
    elbow = events[0].joints[1]
    assert "lookahead" not in elbow.log_likelihood_components
    back = recording.components("", "right_elbow", 0)
    np.testing.assert_array_equal(back["lookahead"], np.zeros(N, np.float32))


def test_the_best_particles_components_are_series(recorded) -> None:
    recording, events = recorded
    series = recording.best_components("", "right_wrist")
    assert sorted(series) == ["C1/colour", "C1/foreground", "C2/colour", "C2/foreground", "total"]
    for name, (frames, values) in series.items():
        assert frames == sorted(events)
        for frame, value in zip(frames, values, strict=True):
            step = events[frame].joints[2]
            best = int(np.argmax(step.log_likelihoods))
            want = (
                step.log_likelihoods[best]
                if name == "total"
                else step.log_likelihood_components[name][best]
            )
            assert value == pytest.approx(want, rel=1e-6, abs=1e-6)


def test_each_views_2d_particles_carry_that_views_components(recorded) -> None:
    recording, _ = recorded
    table = recording._table("/world/cameras/C2/image/particles/right_elbow")
    names = sorted(c.rsplit(":", 1)[1] for c in table.column_names if ":LogLikelihood:" in c)
    assert names == ["C2/colour", "C2/foreground", "lookahead"]


def test_each_views_background_model_is_under_its_image(clip2, tmp_path) -> None:
    """With the video, each view's background (here the image its sidecar gives) is logged
    once, static, at ``image/background``: a JPEG of the camera's size, drawn below the video."""
    config = preset("robust", particles=N)
    path = tmp_path / "backgrounds.rrd"
    with Recorder(path, clip2, config, command=["jcmm-viz", "x"]) as recorder:
        result = run(clip2, config, stop=2, observers=[recorder])
        recorder.finish(result)
    recording = open_recording(path)
    for view in clip2.views:
        table = recording._table(f"/world/cameras/{view.name}/image/background", index=None)
        blob_column = next(c for c in table.column_names if c.endswith(":blob"))
        blob = bytes(table.column(blob_column)[0][0].as_py())
        image = cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_COLOR)
        width, height = view.camera.image_size
        assert image.shape == (height, width, 3)
        given = cv2.imread(str(view.background_path))
        # JPEG at the recording's quality: close to the given image, not bit for bit
        assert np.abs(image.astype(int) - given).mean() < 6.0
        order = next(c for c in table.column_names if c.endswith(":draw_order"))
        assert table.column(order)[0][0].as_py() == -20.0
    # Without the video there is nothing to draw it under: not logged.
    bare = tmp_path / "bare.rrd"
    with Recorder(bare, clip2, config, video=False, command=["jcmm-viz", "x"]) as recorder:
        recorder.finish(run(clip2, config, stop=1, observers=[recorder]))
    table = open_recording(bare)._table("/world/cameras/C1/image/background", index=None)
    assert not any(c.endswith(":blob") for c in table.column_names) or table.num_rows == 0
