"""The real four-camera footage (Pose2Sim's demo, ``../shared/data/real/pose2sim-demo``, or
``$JCMM_REAL_DIR``): it loads as the README describes, the learnt backgrounds know the room,
a short track of all four views follows the arm, the same seed gives the same bits, and the
recording of it reads back. Skipped, saying where it looked, when the footage is absent; the
full figures are benchmarks/real_footage.py's (docs/real-footage.md)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.flow import MIN_TRACKS
from jcmm_viz.pipeline import clip_config, learn_backgrounds, run, track

DATA = Path(
    os.environ.get("JCMM_REAL_DIR")
    or Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "pose2sim-demo"
)
SIDECAR = DATA / "demo.json"
FRAMES = 15  # the arm hangs and starts to rise: the tracker holds it here
N = 60

pytestmark = pytest.mark.skipif(
    not SIDECAR.is_file(),
    reason=f"real footage not found: no {SIDECAR} (set JCMM_REAL_DIR to the pose2sim-demo folder)",
)


@pytest.fixture(scope="module")
def clip():
    return load_clip(SIDECAR)


@pytest.fixture(scope="module")
def config():
    return preset("robust", particles=N)


@pytest.fixture(scope="module")
def backgrounds(clip, config):
    return learn_backgrounds(clip, clip_config(config, clip))


@pytest.fixture(scope="module")
def tracked(clip, config, backgrounds):
    return run(clip, config, stop=FRAMES, backgrounds=backgrounds)


def test_the_demo_loads_as_its_readme_says(clip) -> None:
    assert [v.name for v in clip.views] == ["cam01", "cam02", "cam03", "cam04"]
    assert clip.frame_count == 100 and clip.fps == 60.0
    assert [v.camera.image_size for v in clip.views] == [
        (1080, 1920), (1080, 1920), (1088, 1920), (1088, 1920),
    ]  # fmt: skip
    known = np.isfinite(clip.ground_truth).all(axis=(1, 2))
    assert known[:60].all() and not known[60:].any()
    # "His right shoulder travels 1.25 m": the root moves, so it is tracked and a
    # background is learnt.
    assert clip_config(preset("robust"), clip).track_root


def test_the_learnt_backgrounds_know_the_room(backgrounds) -> None:
    assert len(backgrounds) == 4
    for background in backgrounds:
        assert background.image.shape[:2] in ((960, 540), (960, 544))  # the 540x960 level
        assert background.known.mean() > 0.97


def test_four_views_follow_the_arm_while_it_hangs(tracked) -> None:
    errors = tracked.metrics.per_frame_3d()
    joints = list(tracked.metrics.joints)
    assert errors.shape == (FRAMES - 1, 3)
    wrist = errors[:, joints.index("right_wrist")]
    elbow = errors[:, joints.index("right_elbow")]
    # Measured at N=60, seed 0: wrist 22.4 mm on average, at most 29 mm; elbow 21.2 mm
    # (29.7, 48 and 26.9 before the root stepped by its image motion, and 26.9, 48 and 27.4
    # before it was predicted from it).
    assert wrist.mean() < 35.0 and wrist.max() < 60.0
    assert elbow.mean() < 35.0
    # The shoulder is tracked with the body (not held, Eqn 13), and every joint was judged.
    judged = tracked.lost.summary()
    assert list(judged) == joints and not judged["right_shoulder"].held
    assert all(j.frames == FRAMES - 1 and j.median_ess > 1.0 for j in judged.values())


def test_the_shoulder_follows_the_bodys_image_motion(clip, config, backgrounds) -> None:
    """The root is predicted from the image motion around it on every frame after the
    first, its estimate steps by it, and that step points where the reference's shoulder
    went (measured, seed 0, frames 1-14: cosine 0.71-0.99 with the reference's step, its length
    0.57-1.83 times the reference's; one to three of the four views see the region move)."""
    gt = clip.ground_truth
    cosines, ratios, views = [], [], []
    last = None
    for event, _ in track(clip, config, stop=FRAMES, backgrounds=backgrounds):
        root = event.joints[0]
        previous, last = last, root.estimate.copy()
        if event.frame == 0:
            assert not root.predicted_from_image
            continue
        assert root.predicted_from_image
        reference = gt[event.frame, 0] - gt[event.frame - 1, 0]
        step = np.asarray(root.speed)
        cosines.append(step @ reference / (np.linalg.norm(step) * np.linalg.norm(reference)))
        ratios.append(np.linalg.norm(step) / np.linalg.norm(reference))
        views.append(len(root.image_motion))
        for tracks in root.image_motion.values():
            assert tracks.ndim == 3 and tracks.shape[1:] == (2, 2) and len(tracks) >= MIN_TRACKS
        # and its estimate steps by exactly that (moving_root_follow_flow): 1e-13 mm
        np.testing.assert_allclose(root.estimate - previous, step, rtol=0, atol=1e-9)
    assert min(cosines) > 0.6 and np.median(cosines) > 0.85
    assert 0.5 < np.median(ratios) < 1.5
    assert min(views) >= 1 and np.median(views) >= 2


def test_the_same_seed_gives_the_same_bits(clip, config, backgrounds, tracked) -> None:
    again = run(clip, config, stop=FRAMES, backgrounds=backgrounds)
    np.testing.assert_array_equal(again.metrics.per_frame_3d(), tracked.metrics.per_frame_3d())


def test_a_recording_of_the_footage_reads_back(clip, tmp_path) -> None:
    from click.testing import CliRunner

    from jcmm_viz.cli.main import cli
    from jcmm_viz.rrd import open_recording

    out = tmp_path / "real.rrd"
    args = [str(SIDECAR), "--frames", "0:4", "-n", "20", "--no-video", "-o", str(out)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    recorded = open_recording(out)
    assert [v.name for v in recorded.views] == ["cam01", "cam02", "cam03", "cam04"]
    frames, estimates = recorded.estimates("")
    assert list(frames) == [0, 1, 2, 3] and estimates.shape == (4, 3, 3)
    # Each view's cues and the look-ahead of the wrist, per elbow particle.
    parts = recorded.components("", "right_elbow", 2)
    assert {"cam01/colour", "cam04/foreground", "lookahead"} <= set(parts)
    assert all(len(values) == 20 for values in parts.values())
    # The background pass is timed, and said where the time per frame is.
    said = [line for line in result.output.splitlines() if line.startswith("time per frame")]
    assert len(said) == 1 and "s of it learning the backgrounds" in said[0]
    inspected = CliRunner().invoke(cli, ["inspect", str(out)])
    assert inspected.exit_code == 0, inspected.output
    assert "s of it learning the backgrounds" in inspected.output
    replayed = CliRunner().invoke(cli, ["replay", str(out)])
    assert replayed.exit_code == 0, replayed.output
    assert replayed.stdout.splitlines() == ["identical"]
