"""End-to-end tracking on clips the tests render: accuracy of the presets, SPF against
JCMMPF, determinism, the fallback, other joint trees, and the event stream's contents."""

from __future__ import annotations

import json

import numpy as np
import pytest

from jcmm_viz import synth
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.errors import TrackingError
from jcmm_viz.filters import JCMMPF, SPF, ArmModel
from jcmm_viz.pipeline import run, track
from jcmm_viz.skeleton import Skeleton

FRAMES = 150
#: Frontal motion (the paper's setting) with the wrist moving 250-300 mm in depth.
ACCURACY_SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def frontal_clips(tmp_path_factory):
    root = tmp_path_factory.mktemp("frontal")
    clips = []
    for seed in ACCURACY_SEEDS:
        video, _ = synth.write_clip(root / f"s{seed}", frames=FRAMES, seed=seed, motion="frontal")
        clips.append(load_clip(video))
    return clips


@pytest.fixture(scope="module")
def short_clip(tmp_path_factory):
    video, _ = synth.write_clip(tmp_path_factory.mktemp("short"), frames=20, seed=4, motion="mixed")
    return load_clip(video)


def _wrist_depth_range(clip) -> float:
    depth = clip.camera.world_to_camera(clip.ground_truth)[:, 2, 2]
    return float(np.ptp(depth))


@pytest.fixture(scope="module")
def robust_results(frontal_clips):
    return [run(clip, preset("robust", particles=100)).metrics.summary() for clip in frontal_clips]


def test_clips_move_towards_and_away_from_the_camera(frontal_clips):
    for clip in frontal_clips:
        assert _wrist_depth_range(clip) > 200.0
        across = np.ptp(clip.camera.project(clip.ground_truth[:, 2])[0], axis=0)
        assert across.max() > 60.0  # pixels across the image too


@pytest.mark.parametrize("k", range(len(ACCURACY_SEEDS)))
def test_robust_preset_tracks(robust_results, k):
    summary = robust_results[k]
    wrist, elbow = summary["right_wrist"], summary["right_elbow"]
    assert wrist.frames == FRAMES - 1  # the start frame is given, not tracked
    assert wrist.mean_px <= 5.0
    assert elbow.mean_3d <= 35.0
    assert wrist.mean_3d <= 100.0
    assert wrist.lost_fraction <= 0.25
    assert "right_shoulder" in summary and summary["right_shoulder"].mean_3d == 0.0


def test_paper_preset_runs_end_to_end_and_is_reported(frontal_clips, capsys):
    for clip in frontal_clips:
        result = run(clip, preset("paper", particles=100))
        doc = result.as_dict(clip.video_path.name)
        assert result.frames == FRAMES
        wrist = doc["per_joint"]["right_wrist"]
        assert np.isfinite(wrist["mean_3d"]) and np.all(np.isfinite(wrist["mean"]))
        json.dumps(doc, allow_nan=False)
        print(f"paper preset on {clip.video_path.parent.name}: wrist {wrist['mean_3d']:.0f} mm")


def test_spf_stays_within_a_quarter_of_jcmmpf(frontal_clips, robust_results):
    jcmm = np.mean([s["right_wrist"].mean_3d for s in robust_results])
    spf = np.mean(
        [
            run(c, preset("robust", particles=30, algorithm="spf"))
            .metrics.summary()["right_wrist"]
            .mean_3d
            for c in frontal_clips
        ]
    )
    assert spf <= 1.25 * jcmm


def _estimates(clip, config, stop=None):
    return np.array([event.estimate for event, _ in track(clip, config, stop=stop)])


@pytest.mark.parametrize("algorithm", ["jcmm", "spf"])
def test_same_seed_gives_bit_identical_results(short_clip, algorithm):
    config = preset("robust", particles=20, algorithm=algorithm, seed=7)
    first = _estimates(short_clip, config)
    again = _estimates(short_clip, config)
    assert first.tobytes() == again.tobytes()
    other = _estimates(short_clip, config.replace(seed=8))
    assert not np.array_equal(first, other)


def test_events_hold_the_frame(short_clip):
    config = preset("robust", particles=25)
    events = [event for event, _ in track(short_clip, config, stop=5)]
    assert [e.frame for e in events] == list(range(5))
    e = events[3]
    assert e.time == pytest.approx(3 / short_clip.fps)
    shoulder, elbow, wrist = e.joints
    assert shoulder.n_particles == 0 and np.isnan(shoulder.sphere_radius)
    for step in (elbow, wrist):
        assert step.particles.shape == (25, 3) and step.particles_predicted.shape == (25, 3)
        assert step.rects.shape == (25, 4, 2) and step.projected.shape == (25, 2)
        assert step.weights.sum() == pytest.approx(1.0)
        assert step.log_likelihoods.shape == (25,)
        radii = np.linalg.norm(step.particles - step.sphere_centre, axis=1)
        np.testing.assert_allclose(radii, step.sphere_radius, rtol=1e-9)
        np.testing.assert_allclose(step.sphere_centre, e.estimate[step.parent])
        assert 1.0 <= step.ess <= 25.0
        np.testing.assert_array_equal(e.estimate[step.joint], step.estimate)
    bone = np.linalg.norm(short_clip.ground_truth[0, 1] - short_clip.ground_truth[0, 0])
    assert elbow.sphere_radius == pytest.approx(bone)
    np.testing.assert_array_equal(e.ground_truth, short_clip.ground_truth_at(3))
    assert e.combinations is None


def test_spf_events_hold_the_combinations(short_clip):
    config = preset("robust", particles=8, algorithm="spf")
    events = [event for event, _ in track(short_clip, config, stop=3)]
    combos = events[2].combinations
    assert combos.indices.shape == (64, 2) and combos.weights.shape == (64,)
    assert combos.weights.sum() == pytest.approx(1.0)
    elbow = events[2].joints[1]
    marginal = np.bincount(combos.indices[:, 0], weights=combos.weights, minlength=8)
    np.testing.assert_allclose(elbow.weights, marginal)


def test_spf_refuses_too_many_combinations(short_clip):
    image = next(short_clip.frames(0, 1))[1]
    config = preset("robust", particles=50, algorithm="spf", max_combinations=1000)
    model = ArmModel.build(
        short_clip.camera, short_clip.skeleton, image, short_clip.ground_truth_at(0), config
    )
    with pytest.raises(TrackingError, match="combinations"):
        SPF(model, config)


def test_every_particle_scoring_zero_falls_back_without_nan(short_clip, monkeypatch):
    frames = dict(short_clip.frames(0, 4))
    config = preset("robust", particles=16)
    model = ArmModel.build(
        short_clip.camera, short_clip.skeleton, frames[0], short_clip.ground_truth_at(0), config
    )
    tracker = JCMMPF(model, config)
    tracker.step(0, frames[0])
    tracker.step(1, frames[1])
    monkeypatch.setattr(
        type(model.appearance),
        "log_likelihood",
        lambda self, bins, j, a, b, visible, root=False: np.full(len(np.atleast_2d(b)), -np.inf),
    )
    monkeypatch.setattr(  # what the scoring calls: the same total, with its parts
        type(model.appearance),
        "log_likelihood_parts",
        lambda self, *args, **kwargs: (self.log_likelihood(*args, **kwargs), {}),
    )
    event = tracker.step(2, frames[2])
    for step in event.joints[1:]:
        assert step.fallback
        assert np.all(np.isfinite(step.weights)) and step.weights.sum() == pytest.approx(1.0)
        assert np.all(np.isfinite(step.estimate))
        assert np.linalg.norm(step.estimate - step.sphere_centre) == pytest.approx(
            step.sphere_radius
        )
    assert event.any_fallback


def test_a_two_arm_tree_from_a_shoulder_centre(short_clip):
    """Five joints: a root between the shoulders, the right arm, and the left shoulder."""
    gt = short_clip.ground_truth
    centre = gt[:, 0] + np.array([180.0, 0.0, 0.0])
    left = centre + np.array([180.0, 0.0, 0.0])
    poses = np.concatenate([centre[:, None], gt, left[:, None]], axis=1)
    skeleton = Skeleton.from_names(
        ["centre", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder"],
        [None, "centre", "right_shoulder", "right_elbow", "centre"],
    )
    frames = dict(short_clip.frames(0, 10))
    config = preset("robust", particles=30)
    model = ArmModel.build(short_clip.camera, skeleton, frames[0], poses[0], config)
    for cls in (JCMMPF, SPF):
        cfg = config.replace(particles=30 if cls is JCMMPF else 4)
        tracker = cls(model, cfg)
        for i in range(10):
            event = tracker.step(i, frames[i])
        assert event.estimate.shape == (5, 3)
        assert [s.name for s in event.joints] == list(skeleton.joints)
        assert event.joints[0].n_particles == 0  # the held root
        lengths = np.linalg.norm(
            event.estimate[[1, 2, 3, 4]] - event.estimate[[0, 1, 2, 0]], axis=1
        )
        np.testing.assert_allclose(lengths, model.bone_lengths[[1, 2, 3, 4]], rtol=1e-6)
        if cls is SPF:
            assert event.combinations.indices.shape == (4**4, 4)


def test_root_tracked_by_its_own_filter(short_clip):
    config = preset("robust", particles=30, track_root=True)
    events = [e for e, _ in track(short_clip, config, stop=8)]
    shoulder = events[-1].joints[0]
    assert shoulder.n_particles == 30 and shoulder.weights.sum() == pytest.approx(1.0)
    # The shoulder does not move in these clips; from one camera its depth is unobservable
    # to a patch, but its own filter must keep it on the right pixels.
    assert np.linalg.norm(events[-1].estimate_px[0] - events[-1].ground_truth_px[0]) < 10.0


def test_frame_range_starts_from_that_frames_ground_truth(short_clip):
    events = [e for e, _ in track(short_clip, preset("robust", particles=20), start=5, stop=9)]
    assert [e.frame for e in events] == [5, 6, 7, 8]
    np.testing.assert_array_equal(events[0].estimate, short_clip.ground_truth_at(5))


def _benchmark(name: str):
    """``benchmarks/<name>.py`` as a module (the benchmarks are scripts, not a package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"{name}_benchmark", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _real_footage_benchmark():
    return _benchmark("real_footage")


def test_run_builds_its_filter_with_the_factory_it_is_given(short_clip):
    config = preset("robust", particles=30, track_root=True)
    built = []

    def make(model, cfg):
        built.append(cfg)
        return JCMMPF(model, cfg)

    default = run(short_clip, config, stop=10).metrics.per_frame_3d()
    made = run(short_clip, config, stop=10, make=make).metrics.per_frame_3d()
    assert len(built) == 1 and built[0].particles == 30
    np.testing.assert_array_equal(made, default)  # the default factory is the same filter


def test_given_joints_end_every_frame_at_the_reference(short_clip):
    # benchmarks/real_footage.py --given: the study of how the arm does below exact joints.
    config = preset("robust", particles=30, track_root=True)
    make = _real_footage_benchmark().given_joints(short_clip, ("right_shoulder",))
    result = run(short_clip, config, stop=10, make=make)
    errors = result.metrics.per_frame_3d()
    joints = list(result.metrics.joints)
    np.testing.assert_allclose(errors[:, joints.index("right_shoulder")], 0.0, atol=1e-9)
    assert np.all(errors[:, joints.index("right_wrist")] > 0.0)
    with pytest.raises(SystemExit, match="joint-chain filter"):
        run(short_clip, preset("robust", algorithm="spf", particles=5), stop=2, make=make)


def test_mediapipes_condition_fits_one_rotation_and_scale_for_the_clip():
    # benchmarks/real_footage.py --mediapipe: the data README's protocol for MediaPipe's figure.
    aligned_arm_errors = _real_footage_benchmark().aligned_arm_errors
    rng = np.random.default_rng(7)
    reference = rng.normal(0.0, 300.0, size=(12, 3, 3))
    angle = np.radians(35.0)
    turn = np.array(
        [[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0, 0, 1]]
    )
    arms = reference[:, 1:] - reference[:, :1]
    turned = reference.copy()
    turned[:, 1:] = reference[:, :1] + 0.8 * arms @ turn.T
    errors = aligned_arm_errors(turned, reference)
    assert errors.shape == (12, 3)
    np.testing.assert_allclose(errors, 0.0, atol=1e-9)  # undone exactly
    mirrored = reference.copy()
    mirrored[:, 1:, 0] = reference[:, :1, 0] - arms[..., 0]
    errors = aligned_arm_errors(mirrored, reference)
    assert np.all(errors[:, 0] == 0.0)
    assert errors[:, 1:].mean() > 50.0  # a mirror is no rotation: it is not fitted away
    frame = aligned_arm_errors(turned[:1] + [[0, 0, 0], [0, 0, 40.0], [0, 0, 0]], reference[:1])
    assert frame[0, 1] > 0.0  # one frame off stays off


def test_the_late_count_is_the_detectors_wrist_frames_past_the_reference(tmp_path, monkeypatch):
    # benchmarks/real_footage.py --late: the frames from FRAMES on that the detector flags
    # the wrist on, the whole clip tracked; the errors are of every frame with a reference
    # (on the real footage, frames 0-59 only).
    bench = _real_footage_benchmark()
    monkeypatch.setattr(bench, "FRAMES", 6)
    _, sidecar = synth.write_clip(tmp_path, frames=14, seed=2, motion="fast", name="late")
    changes = {"particles": 8, "sigma": 40.0}  # few particles, small steps: lost often
    late = bench.track(sidecar, changes, 0, 6, late=True)
    plain = bench.track(sidecar, changes, 0, 6)
    assert plain["late"] is None and plain["late_frames"] is None and plain["frames"] == 5
    assert late["late_frames"] == 14 - 6 and late["frames"] == 13
    detector = run(load_clip(sidecar), preset("robust", **changes, seed=0)).lost
    flagged = detector.lost_frames["right_wrist"]
    assert late["late"] == sum(f >= 6 for f in flagged) and late["late"] > 0


def test_the_full_frames_run_is_the_same_run(tmp_path):
    # benchmarks/real_footage.py --full-frames: only the time differs (each view decoded
    # again, at full size); the clip scored at half size so the frames tracked differ.
    bench = _real_footage_benchmark()
    _, sidecar = synth.write_clip(tmp_path, frames=6, seed=2, motion="fast", name="full")
    changes = {"particles": 8, "max_image_side": 320}
    level = bench.track(sidecar, changes, 0, 6)
    full = bench.track(sidecar, changes, 0, 6, full_frames=True)
    np.testing.assert_array_equal(level["errors"], full["errors"])
    assert level["frames"] == full["frames"] == 5


@pytest.mark.parametrize("algorithm", ["jcmm", "spf"])
def test_a_clip_of_its_root_alone_runs_with_either_filter(make_clip, algorithm):
    """One joint (allowed: "joints non-empty") held still leaves nothing to track: either
    filter's estimate is the given root every frame (SPF has one empty combination)."""
    from conftest import ARM_POSITIONS

    files = make_clip(4, joints=["right_shoulder"], parents=[None], positions=ARM_POSITIONS[:1])
    config = preset("robust", algorithm=algorithm, particles=5)
    events = [event for event, _ in track(load_clip(files.video), config)]
    assert [event.frame for event in events] == [0, 1, 2, 3]
    for event in events:  # held at frame 0's ground truth, while it drifts 10 mm a frame
        np.testing.assert_array_equal(event.estimate, [ARM_POSITIONS[0]])
        assert [step.n_particles for step in event.joints] == [0]


def test_the_late_reference_scores_the_frames_past_the_datas(tmp_path, monkeypatch):
    # benchmarks/real_footage.py --late-reference: frames from FRAMES on scored against
    # another clip's ground truth (the re-created reference), frames before as always.
    bench = _real_footage_benchmark()
    monkeypatch.setattr(bench, "FRAMES", 6)
    _, sidecar = synth.write_clip(tmp_path, frames=12, seed=2, motion="fast", name="late")
    truth = load_clip(sidecar)
    changes = {"particles": 8}
    scored = bench.track(sidecar, changes, 0, 6, late=True, late_truth=truth)
    errors = run(truth, preset("robust", **changes, seed=0)).metrics.per_frame_3d()
    past = errors[5:]  # frames 6-11 (per_frame_3d starts at frame 1)
    for i, joint in enumerate(bench.JOINTS):
        assert scored[f"late_{joint}"] == pytest.approx(past[:, i].mean(), abs=1e-9)
    assert scored["late_known"] == 6
    assert scored["late_lost"] == int((past[:, 2] > bench.LOST_MM).sum())
    assert "late_lost" not in bench.track(sidecar, changes, 0, 6, late=True)


def test_frame_errors_take_each_frame_from_the_first_truth_that_knows_it():
    # benchmarks/real_footage.frame_errors, which the late scores and the whole-clip figure
    # share: the data's reference first, the re-created one where it has none.
    bench = _real_footage_benchmark()

    class Truth:
        def __init__(self, poses):
            self.poses = poses

        def ground_truth_at(self, frame):
            return self.poses.get(frame)

    pose = np.zeros((3, 3))
    first = Truth({0: pose, 1: pose})
    second = Truth({1: pose + 100.0, 2: pose + [[3.0, 4.0, 0.0]] * 3})
    estimates = {f: np.zeros((3, 3)) for f in (0, 1, 2, 3)}
    errors = bench.frame_errors(estimates, first, second)
    assert sorted(errors) == [0, 1, 2]  # frame 3: neither knows it
    np.testing.assert_array_equal(errors[1], [0.0, 0.0, 0.0])  # the first truth's, not 173 mm
    np.testing.assert_array_equal(errors[2], [5.0, 5.0, 5.0])


def test_the_re_created_reference_triangulates_and_relabels_each_view():
    # benchmarks/pose2sim_reference.py: exact landmarks in four views, one view's left and
    # right swapped, one joint off by 200 px in another: the right arm comes back exactly.
    from jcmm_viz.camera import Camera

    reference = _benchmark("pose2sim_reference")
    K = np.array([[1500.0, 0, 540], [0, 1500.0, 960], [0, 0, 1]])
    centre = np.array([0.0, 0.0, 1300.0])
    cameras = [
        Camera.look_at(centre + 3500 * np.array([np.cos(a), np.sin(a), 0.1]), centre,
                       [0, 0, 1], K, (1080, 1920))
        for a in np.radians([0.0, 80.0, 170.0, 260.0])
    ]  # fmt: skip
    right = np.array([[-150.0, 0, 1400], [-180, -40, 1140], [-120, -90, 900]])
    left = right * [-1, 1, 1]
    views = []
    for k, camera in enumerate(cameras):
        marks = np.zeros((33, 3))
        marks[:, 2] = 0.9
        for indices, arm in ((reference.RIGHT, right), (reference.LEFT, left)):
            if k == 2:  # this view swaps the labels
                indices = reference.LEFT if indices == reference.RIGHT else reference.RIGHT
            marks[list(indices), :2] = camera.project(arm)[0]
        views.append(marks)
    views[1][reference.RIGHT[1], :2] += 200.0  # an elbow detected far off: RANSAC drops it
    triangulator = reference.Triangulator(cameras)
    assert triangulator.labelling(views) == (0, 0, 1, 0)
    np.testing.assert_allclose(triangulator.frame(views), right, atol=1e-6)
