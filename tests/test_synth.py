"""Synthetic clip bundles: trajectory properties, rendering, determinism, sidecar and CLI."""

from __future__ import annotations

import json
from itertools import islice
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from jcmm_viz import synth
from jcmm_viz.cli.synth import synth as synth_command
from jcmm_viz.skeleton import Skeleton

FPS = 25.0


def _wrist_speed(traj: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(traj[:, 2], axis=0), axis=1) * FPS / 1000.0


def _angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    cos = np.sum(u * v, axis=-1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


@pytest.mark.parametrize("motion", sorted(synth.MOTIONS))
@pytest.mark.parametrize("seed", [0, 1])
def test_trajectory_is_a_rigid_arm_with_a_fixed_shoulder(motion: str, seed: int) -> None:
    traj = synth.arm_trajectory(150, seed=seed, motion=motion)
    assert traj.shape == (150, 3, 3)
    assert np.all(np.isfinite(traj))
    skeleton = Skeleton.from_names(synth.JOINTS, synth.PARENTS)
    lengths = np.array([skeleton.bone_lengths(pose)[1:] for pose in traj])
    assert np.ptp(lengths, axis=0).max() < 1e-6
    assert 270 < lengths[0, 0] < 310 and 250 < lengths[0, 1] < 290
    assert np.array_equal(traj[:, 0], np.broadcast_to(traj[0, 0], (150, 3)))
    np.testing.assert_allclose(traj[0, 0], [-180.0, 0.0, 1400.0], atol=30.0)
    # Elbow flexion (the angle between the bones' directions) stays anatomical.
    flexion = _angle_deg(traj[:, 1] - traj[:, 0], traj[:, 2] - traj[:, 1])
    assert flexion.min() >= 10.0 - 1e-6 and flexion.max() <= 130.0 + 1e-6
    # Smooth: the wrist's acceleration stays that of a brisk human gesture (< 15 m/s^2).
    accel = np.linalg.norm(np.diff(traj[:, 2], 2, axis=0), axis=1) * FPS**2 / 1000.0
    assert accel.max() < 15.0
    speed = _wrist_speed(traj)
    assert 0.8 < speed.max() <= 1.5


@pytest.mark.parametrize("motion", ["mixed", "depth"])
def test_trajectory_moves_toward_and_away_from_the_camera(motion: str) -> None:
    for seed in (0, 1, 2):
        traj = synth.arm_trajectory(150, seed=seed, motion=motion)
        depth = synth.synth_camera(seed).world_to_camera(traj[:, 2])[:, 2]
        assert np.ptp(depth) > 150.0, (seed, np.ptp(depth))


def test_fast_reaches_its_peak_and_across_stays_in_the_image_plane() -> None:
    fast = _wrist_speed(synth.arm_trajectory(150, seed=0, motion="fast"))
    assert 1.4 < fast.max() <= 1.5
    cam = synth.synth_camera(0)
    across = cam.world_to_camera(synth.arm_trajectory(150, seed=0, motion="across")[:, 2])
    depth = cam.world_to_camera(synth.arm_trajectory(150, seed=0, motion="depth")[:, 2])
    assert np.ptp(across[:, 2]) < np.ptp(depth[:, 2])
    assert np.ptp(across[:, 0]) > np.ptp(depth[:, 0])


@pytest.mark.parametrize("motion", sorted(synth.MOTIONS))
def test_joints_project_inside_the_image_in_front_of_the_camera(motion: str) -> None:
    for seed in (0, 1, 2):
        cam = synth.synth_camera(seed)
        traj = synth.arm_trajectory(150, seed=seed, motion=motion)
        uv, in_front = cam.project(traj)
        assert in_front.all()
        assert cam.in_image(uv, margin=20.0).all()
        assert (cam.world_to_camera(traj)[..., 2] > 2500.0).all()


def test_trajectory_is_pure_and_seeded() -> None:
    a = synth.arm_trajectory(40, seed=3)
    assert np.array_equal(a, synth.arm_trajectory(40, seed=3))
    assert not np.allclose(a, synth.arm_trajectory(40, seed=4))
    with pytest.raises(ValueError, match="motion"):
        synth.arm_trajectory(10, motion="sideways")
    with pytest.raises(ValueError, match="seed"):
        synth.arm_trajectory(10, seed=-1)


def test_camera_matches_the_scene() -> None:
    cam = synth.synth_camera(0)
    assert cam.image_size == (640, 480)
    assert abs(cam.K[0, 0] - 1000) < 40 and abs(cam.K[1, 1] - 1000) < 40
    assert abs(cam.K[0, 2] - 319.5) < 8 and abs(cam.K[1, 2] - 239.5) < 8
    assert -0.07 < cam.dist[0] < -0.03 and 0.0 < cam.dist[1] < 0.02
    np.testing.assert_allclose(cam.centre_world, [300, -3500, 1300], atol=150)
    # The upper arm spans 60-120 px when it lies across the view.
    uv, _ = cam.project(np.array([[-180.0, 0.0, 1400.0], [-470.0, 0.0, 1400.0]]))
    assert 60 < np.linalg.norm(uv[1] - uv[0]) < 120
    assert np.array_equal(synth.synth_camera(0).R, cam.R)
    assert not np.array_equal(synth.synth_camera(1).K, cam.K)


def _hue_sat(image: np.ndarray, uv: np.ndarray) -> tuple[float, float]:
    u, v = (int(round(x)) for x in uv)
    patch = cv2.cvtColor(image[v - 1 : v + 2, u - 1 : u + 2], cv2.COLOR_BGR2HSV)
    return float(np.median(patch[..., 0])), float(np.median(patch[..., 1]))


def _hue_of(bgr: tuple[int, int, int]) -> float:
    return float(cv2.cvtColor(np.uint8([[bgr]]), cv2.COLOR_BGR2HSV)[0, 0, 0])


def _point_segment_px(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    s = np.clip((p - a) @ ab / max(ab @ ab, 1e-9), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + s * ab)))


def test_rendered_limbs_have_their_colours() -> None:
    seed = 0
    cam = synth.synth_camera(seed)
    traj = synth.arm_trajectory(60, seed=seed)
    # Pick early frames where neither limb's middle is covered by the other limb or the hand.
    chosen = []
    for i, (s, e, w) in enumerate(traj[:40]):
        tip = w + synth.HAND_LENGTH * (w - e) / np.linalg.norm(w - e)
        uv, _ = cam.project(np.array([s, e, w, tip, (s + e) / 2, (e + w) / 2]))
        us, ue, uw, ut, mid_upper, mid_fore = uv
        if (
            _point_segment_px(mid_upper, ue, ut) > 22
            and _point_segment_px(mid_fore, us, ue) > 22
            and _point_segment_px(mid_fore, uw, ut) > 22
        ):
            chosen.append((i, mid_upper, mid_fore))
    assert len(chosen) >= 2
    wanted = {i for i, _, _ in chosen[:3]}
    frames = dict(
        (i, f)
        for i, f in enumerate(islice(synth.render_frames(traj, cam, seed=seed), max(wanted) + 1))
        if i in wanted
    )
    sleeve, skin = _hue_of(synth.COLOURS["sleeve"]), _hue_of(synth.COLOURS["skin"])
    for i, mid_upper, mid_fore in chosen[:3]:
        image = frames[i]
        assert image.shape == (480, 640, 3) and image.dtype == np.uint8
        hue, sat = _hue_sat(image, mid_upper)
        assert abs(hue - sleeve) < 8 and sat > 120, (i, hue, sat)
        hue, sat = _hue_sat(image, mid_fore)
        assert abs(hue - skin) < 8 and 60 < sat < 200, (i, hue, sat)


def test_render_is_deterministic_and_seeded() -> None:
    cam = synth.synth_camera(0)
    traj = synth.arm_trajectory(5, seed=0)
    a = list(synth.render_frames(traj, cam, seed=0))
    b = list(synth.render_frames(traj, cam, seed=0))
    c = list(synth.render_frames(traj, cam, seed=1))
    assert len(a) == 5
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])
    # Noise is per frame and of the requested size (the static background barely moves).
    clean = next(iter(synth.render_frames(traj, cam, seed=0, noise=0.0)))
    diff = a[0].astype(float) - clean
    assert 1.5 < diff[:100, 500:].std() < 2.5


def test_render_rejects_bad_input() -> None:
    cam = synth.synth_camera(0)
    with pytest.raises(ValueError, match="shape"):
        synth.render_frames(np.zeros((4, 2, 3)), cam)
    with pytest.raises(ValueError, match="noise"):
        synth.render_frames(synth.arm_trajectory(3), cam, noise=-1.0)


def _decode(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, image = cap.read()
        if not ok:
            break
        frames.append(image)
    cap.release()
    return frames


def test_write_clip_bundle(tmp_path: Path) -> None:
    video, sidecar = synth.write_clip(tmp_path / "a" / "b", frames=4, seed=2, name="demo")
    assert video == tmp_path / "a" / "b" / "demo.avi" and video.stat().st_size > 0
    assert sidecar == tmp_path / "a" / "b" / "demo.json"
    assert sorted(p.name for p in video.parent.iterdir()) == ["demo.avi", "demo.json"]
    data = json.loads(sidecar.read_text())
    assert list(data)[:9] == [
        "schema", "video", "fps", "units", "camera", "joints", "parents", "ground_truth", "synth"
    ]  # fmt: skip
    assert data["schema"] == "jcmm-clip/1" and data["video"] == "demo.avi"
    assert data["fps"] == 25.0 and data["units"] == "mm"
    camera = data["camera"]
    assert camera["image_size"] == [640, 480]
    assert np.shape(camera["K"]) == (3, 3) and np.shape(camera["R"]) == (3, 3)
    assert np.shape(camera["dist"]) == (5,) and np.shape(camera["t"]) == (3,)
    cam = synth.synth_camera(2)
    np.testing.assert_array_equal(camera["K"], cam.K)
    np.testing.assert_array_equal(camera["t"], cam.t)
    assert data["joints"] == ["right_shoulder", "right_elbow", "right_wrist"]
    assert data["parents"] == [None, "right_shoulder", "right_elbow"]
    assert np.shape(data["ground_truth"]) == (4, 3, 3)
    np.testing.assert_array_equal(data["ground_truth"], synth.arm_trajectory(4, seed=2))
    info = data["synth"]
    assert info["seed"] == 2 and info["noise"] == 2.0 and info["motion"] == "mixed"
    assert info["version"] == 1
    frames = _decode(video)
    assert len(frames) == 4 and frames[0].shape == (480, 640, 3)


def test_write_clip_is_byte_deterministic(tmp_path: Path) -> None:
    a = synth.write_clip(tmp_path / "a", frames=3, seed=5)
    b = synth.write_clip(tmp_path / "b", frames=3, seed=5)
    c = synth.write_clip(tmp_path / "c", frames=3, seed=6)
    assert a[1].read_bytes() == b[1].read_bytes()
    assert a[1].read_bytes() != c[1].read_bytes()
    fa, fb, fc = _decode(a[0]), _decode(b[0]), _decode(c[0])
    assert len(fa) == 3
    assert all(np.array_equal(x, y) for x, y in zip(fa, fb, strict=True))
    assert not np.array_equal(fa[0], fc[0])


def test_write_clip_with_an_external_trajectory(tmp_path: Path) -> None:
    traj = synth.arm_trajectory(3, seed=1, motion="depth") + [20.0, 0.0, -30.0]
    video, sidecar = synth.write_clip(tmp_path, trajectory=traj, frames=99, name="mocap")
    data = json.loads(sidecar.read_text())
    np.testing.assert_array_equal(data["ground_truth"], traj)
    assert data["synth"]["motion"] == "external"
    assert len(_decode(video)) == 3


def test_write_clip_rejects_a_bad_name(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="name"):
        synth.write_clip(tmp_path, frames=3, name="../x")


def _one_error_line(output: str) -> str:
    assert "Traceback" not in output
    errors = [line for line in output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1, output
    return errors[0]


def test_cli_writes_the_bundle_and_prints_the_paths(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = CliRunner().invoke(
        synth_command, [str(out), "--frames", "3", "--seed", "1", "--motion", "depth"]
    )
    assert result.exit_code == 0, result.output
    assert result.output.splitlines() == [str(out / "clip.avi"), str(out / "clip.json")]
    data = json.loads((out / "clip.json").read_text())
    assert data["synth"]["motion"] == "depth" and len(data["ground_truth"]) == 3


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--frames", "2"], "--frames"),
        (["--noise", "-1"], "--noise"),
        (["--seed", "-3"], "--seed"),
        (["--motion", "sideways"], "--motion"),
    ],
)
def test_cli_rejects_bad_options(tmp_path: Path, args: list[str], needle: str) -> None:
    result = CliRunner().invoke(synth_command, [str(tmp_path / "out"), *args])
    assert result.exit_code != 0
    assert needle in _one_error_line(result.output)
    assert not (tmp_path / "out").exists()


def test_cli_reports_an_unwritable_out_dir(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    result = CliRunner().invoke(synth_command, [str(blocker / "out"), "--frames", "3"])
    assert result.exit_code == 2  # a path problem: a usage error, before any work
    assert result.output.strip() == _one_error_line(result.output)
    assert str(blocker / "out") in result.output


def test_the_clip_reader_loads_a_written_bundle(tmp_path: Path) -> None:
    clip_module = pytest.importorskip("jcmm_viz.clip")
    video, _ = synth.write_clip(tmp_path, frames=3, seed=4, motion="across")
    clip = clip_module.load_clip(video)
    assert clip.frame_count == 3 and clip.fps == 25.0
    np.testing.assert_array_equal(
        clip.ground_truth, synth.arm_trajectory(3, seed=4, motion="across")
    )
    np.testing.assert_array_equal(clip.camera.K, synth.synth_camera(4).K)
    assert sum(1 for _ in clip.frames(0, 3)) == 3
