"""Synthetic clip bundles: trajectory properties, rendering, determinism, sidecar and CLI."""

from __future__ import annotations

import hashlib
import json
from itertools import combinations, islice
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import pinned

from jcmm_viz import synth
from jcmm_viz.camera import Camera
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


# --------------------------------------------------------------------------------------------
# Multi-view clips (--views N)

#: sha256 of the one-view bundles as written before multi-view clips existed (the commit
#: before "synth: write_clip(views=N)"): views=1 must keep writing exactly these bytes. The
#: video bytes are those of OpenCV's built-in MJPEG encoder (opencv-python 4.x/5.x here). One
#: pair per kind of machine (:func:`conftest.simd_kind`): OpenCV's float kernels render other
#: pixels with AVX-512 than with AVX2, and numpy's trigonometry moves the trajectory's last
#: digits ("avx2" taken on an AMD EPYC from the code of 5d0239b, where "avx512" held on Intel;
#: "avx512-libm" on an AMD EPYC Zen 5 from 095e00e: the Xeon's video, the Zen 3's sidecar).
ONE_VIEW_PINS = {
    ("frontal", 4, 2, 2.0, "pin"): {
        "avx512-libm": (
            "f81758a15f4ba0648b23e68b00a812256a079d0f3eddfd1cc7d0ca9443391d2f",
            "76a329686c2495001d19dc3033b0352736542ef96e4b6ae6485f3ca4a2291a8d",
        ),
        "avx512": (
            "f81758a15f4ba0648b23e68b00a812256a079d0f3eddfd1cc7d0ca9443391d2f",
            "76a329686c2495001d19dc3033b0352736542ef96e4b6ae6485f3ca4a2291a8d",
        ),
        "avx2": (
            "2c19999cda83a94785d5c86c9bf2c35c735d968bc2560981be5cf9da7d9cbe62",
            "76a329686c2495001d19dc3033b0352736542ef96e4b6ae6485f3ca4a2291a8d",
        ),
    },
    ("mixed", 3, 7, 0.0, "pin2"): {
        "avx512-libm": (
            "d3e4a01487b844f4282472e5096a2961aee9027d211aaf16033eb7c1339257ad",
            "37c34d5e8f75db7bc18632a8adb9fc377f36657b5866ed661f371ef384aaa26d",
        ),
        "avx512": (
            "d3e4a01487b844f4282472e5096a2961aee9027d211aaf16033eb7c1339257ad",
            "fb688b53417df988a3839a04dd81a9110834f1c904b3af49046899559ab7dd62",
        ),
        "avx2": (
            "1fda849cf0cc1102801287f2b736ef329902f6681f5247790fc045ebc8829d61",
            "37c34d5e8f75db7bc18632a8adb9fc377f36657b5866ed661f371ef384aaa26d",
        ),
    },
}


@pytest.mark.parametrize("views", [None, 1])
@pytest.mark.parametrize("key", sorted(ONE_VIEW_PINS))
def test_one_view_clip_is_unchanged(tmp_path: Path, key: tuple, views: int | None) -> None:
    motion, frames, seed, noise, name = key
    extra = {} if views is None else {"views": views}
    video, sidecar = synth.write_clip(
        tmp_path, frames=frames, seed=seed, noise=noise, motion=motion, name=name, **extra
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{name}.avi", f"{name}.json"]
    digests = tuple(hashlib.sha256(p.read_bytes()).hexdigest() for p in (video, sidecar))
    assert digests == pinned(ONE_VIEW_PINS[key])


def test_multi_view_cameras_surround_the_arm() -> None:
    cams = synth.multi_view_cameras(3, synth.MAX_VIEWS)
    first = synth.synth_camera(3)
    for name in ("K", "R", "t", "dist"):
        assert np.array_equal(getattr(cams[0], name), getattr(first, name))
    # The list for n is the first n of the list for MAX_VIEWS; another seed moves them.
    for n in (1, 3):
        short = synth.multi_view_cameras(3, n)
        assert [c.t.tolist() for c in short] == [c.t.tolist() for c in cams[:n]]
    assert not np.allclose(synth.multi_view_cameras(4, 3)[2].t, cams[2].t)
    target = np.array([-150.0, 0.0, 1150.0])
    azimuths = []
    for cam in cams:
        rel = cam.centre_world - target
        assert 3350 < np.linalg.norm(rel) < 3700
        assert 1200 < cam.centre_world[2] < 1400  # the same height
        uv, _ = cam.project(target)  # each looks at the arm's region
        assert np.linalg.norm(uv - [319.5, 239.5]) < 30
        azimuths.append(np.degrees(np.arctan2(rel[1], rel[0])) + 90.0)
    offsets = np.array(azimuths) - azimuths[0] - [0, -90, -135, -45, 45, 180, 90, 135]
    assert np.all(np.abs((offsets + 180.0) % 360.0 - 180.0) < 10.5), offsets
    for bad in (0, synth.MAX_VIEWS + 1, 2.0, True):
        with pytest.raises(ValueError, match="views"):
            synth.multi_view_cameras(0, bad)


def _camera_of(entry: dict) -> Camera:
    c = entry["camera"]
    return Camera(K=c["K"], R=c["R"], t=c["t"], image_size=c["image_size"], dist=c["dist"])


def test_three_view_bundle(tmp_path: Path) -> None:
    video, sidecar = synth.write_clip(
        tmp_path / "mv", frames=4, seed=2, motion="frontal", views=3, name="take"
    )
    assert video == tmp_path / "mv" / "take_C1.avi" and sidecar == tmp_path / "mv" / "take.json"
    assert sorted(p.name for p in video.parent.iterdir()) == [
        "take.json", "take_C1.avi", "take_C2.avi", "take_C3.avi"
    ]  # fmt: skip
    data = json.loads(sidecar.read_text())
    assert list(data) == [
        "schema", "fps", "units", "views", "joints", "parents", "ground_truth", "synth"
    ]  # fmt: skip
    assert data["schema"] == "jcmm-clip/2" and data["fps"] == 25.0 and data["units"] == "mm"
    assert [v["name"] for v in data["views"]] == ["C1", "C2", "C3"]
    assert [v["video"] for v in data["views"]] == ["take_C1.avi", "take_C2.avi", "take_C3.avi"]
    assert all(sorted(v) == ["camera", "name", "video"] for v in data["views"])
    cameras = synth.multi_view_cameras(2, 3)
    for entry, cam in zip(data["views"], cameras, strict=True):
        assert sorted(entry["camera"]) == ["K", "R", "dist", "image_size", "t"]
        assert entry["camera"]["image_size"] == [640, 480]
        for name in ("K", "R", "t", "dist"):
            np.testing.assert_array_equal(entry["camera"][name], getattr(cam, name))
    centres = [_camera_of(v).centre_world for v in data["views"]]
    assert min(np.linalg.norm(a - b) for a, b in combinations(centres, 2)) > 2000
    np.testing.assert_array_equal(
        data["ground_truth"], synth.arm_trajectory(4, seed=2, motion="frontal")
    )
    # Everything the one-view sidecar says, but the video and the camera, and where the views are.
    _, one_sidecar = synth.write_clip(tmp_path / "one", frames=4, seed=2, motion="frontal")
    one = json.loads(one_sidecar.read_text())
    assert {k: v for k, v in one.items() if k not in ("schema", "video", "camera")} == {
        k: v for k, v in data.items() if k not in ("schema", "views", "synth")
    } | {"synth": one["synth"]}
    assert {k: v for k, v in data["synth"].items() if k != "views"} == one["synth"]
    assert [v["name"] for v in data["synth"]["views"]] == ["C1", "C2", "C3"]
    assert data["views"][0]["camera"] == one["camera"]
    # View C1 is the one-view clip, byte for byte.
    assert video.read_bytes() == (tmp_path / "one" / "clip.avi").read_bytes()
    # Each video is its view's render (up to MJPEG), not a copy of another view.
    decoded = [_decode(video.with_name(v["video"])) for v in data["views"]]
    renders = [list(r) for r in synth.render_views(data["ground_truth"], seed=2, views=3)]
    for frames, rendered in zip(decoded, renders, strict=True):
        assert len(frames) == 4
        for a, b in zip(frames, rendered, strict=True):
            assert np.abs(a.astype(float) - b).mean() < 3.0
    for a, b in combinations(decoded, 2):
        assert np.abs(a[0].astype(float) - b[0]).mean() > 15.0


def test_render_views_starts_with_the_one_view_render() -> None:
    traj = synth.arm_trajectory(3, seed=5)
    views = synth.render_views(traj, seed=5, views=2)
    assert len(views) == 2
    one = synth.render_frames(traj, synth.synth_camera(5), seed=5)
    assert all(np.array_equal(a, b) for a, b in zip(views[0], one, strict=True))
    # Each view has its own noise: C2 rendered with and without it differs by about 2 grey
    # levels, and not the way C1's noise does.
    noisy = next(synth.render_views(traj, seed=5, views=2)[1])
    clean = next(synth.render_views(traj, seed=5, views=2, noise=0.0)[1])
    diff = noisy.astype(float) - clean
    assert 1.5 < diff[:100, 500:].std() < 2.5
    c1 = next(synth.render_frames(traj, synth.synth_camera(5), seed=5)).astype(float)
    c1 -= next(synth.render_frames(traj, synth.synth_camera(5), seed=5, noise=0.0))
    assert abs(np.corrcoef(diff.ravel(), c1.ravel())[0, 1]) < 0.05


def test_the_backdrop_is_one_scene() -> None:
    """Every view sees one backdrop at infinity: C1's own background over C1's field of view
    (projected back through C1 it is exactly C1's image) and a panorama elsewhere, which the
    other views see from their own directions."""
    cams = synth.multi_view_cameras(0, synth.MAX_VIEWS)
    first = synth._background(0, cams[0].image_size)
    panorama = synth._backdrop(0)
    np.testing.assert_array_equal(synth._view_background(cams[0], cams[0], first, panorama), first)
    # A camera elsewhere, turned like C1, sees the same thing (the backdrop is at infinity).
    moved = Camera(K=cams[0].K, R=cams[0].R, t=cams[0].t + [900.0, -300.0, 50.0],
                   image_size=cams[0].image_size, dist=cams[0].dist)  # fmt: skip
    np.testing.assert_array_equal(synth._view_background(moved, cams[0], first, panorama), first)
    # A camera turned 90 degrees sees only the panorama, the part at that azimuth.
    seen = synth._view_background(cams[1], cams[0], np.zeros_like(first), panorama)
    assert seen.min(axis=-1).mean() > 60  # nothing of C1's (here black) image


def _colour_seen(point: np.ndarray, eye: np.ndarray, parts: list, margin: float = 12.0):
    """The colour of the first surface on the ray from ``eye`` to ``point`` (the 3D scene's
    own occlusion: capsules, an open end a flat cut), or None where it is a close call: a
    surface of another colour within ``margin`` mm of the ray before it, or the ray only
    grazing that surface (not entering it shrunk by ``margin``)."""
    # The last 1.5 m of the ray, where the subject is, in 2 mm steps.
    n = 750
    line = point + np.linspace(1500.0, 0.0, n)[:, None] * _unit(eye - point)

    def first(part, pad: float, d: np.ndarray, s: np.ndarray, length: float) -> int:
        inside = d < part.radius + pad
        if length > 0:
            inside &= (s >= -pad / length) | part.cap_a
            inside &= (s <= 1 + pad / length) | part.cap_b
        hit = np.flatnonzero(inside)
        return int(hit[0]) if hit.size else n

    entries: dict = {}  # colour -> first step inside at pad 0, -margin, +margin
    for part in parts:
        ab = part.b - part.a
        length = float(np.linalg.norm(ab))
        s = np.zeros(n) if length == 0 else (line - part.a) @ ab / length**2
        d = np.linalg.norm(line - (part.a + np.clip(s, 0.0, 1.0)[:, None] * ab), axis=1)
        hits = [first(part, pad, d, s, length) for pad in (0.0, -margin, margin)]
        old = entries.get(part.colour, [n, n, n])
        entries[part.colour] = [min(a, b) for a, b in zip(old, hits, strict=True)]
    colour = min(entries, key=lambda c: entries[c][0])
    shrunk = entries[colour][1]
    if shrunk == n or any(v[2] < shrunk for c, v in entries.items() if c != colour):
        return None
    return colour


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def test_projected_ground_truth_lands_on_the_arm_in_every_view() -> None:
    """In every view, the ground truth projected through that view's camera lands where the
    3D scene says it is seen: on the sleeve, skin or glove around each joint, or on the body
    part that hides it from that camera."""
    seed = 0
    # Every third pose of a 30-frame motion (each frame is rendered on its own).
    traj = synth.arm_trajectory(30, seed=seed, motion="mixed")[::3]
    cams = synth.multi_view_cameras(seed, synth.MAX_VIEWS)
    renders = [list(r) for r in synth.render_views(traj, seed=seed, noise=0.0, views=len(cams))]
    arm = {synth.COLOURS[k] for k in ("sleeve", "skin", "glove")}
    skip = {synth.COLOURS["trousers"], synth.COLOURS["hair"]}  # too dull for a hue test
    hidden = 0
    for k, cam in enumerate(cams):
        checked = {"on the arm": 0, "hidden": 0}
        for i in range(len(traj)):
            s, e, w = traj[i]
            up, fore = (s - e) / np.linalg.norm(s - e), (w - e) / np.linalg.norm(w - e)
            # The joints, and either side of the elbow and the wrist (beyond the other limb's
            # radius, so each probe lies in one limb only).
            probes = (s, e, w, e + 40 * up, e + 50 * fore, w - 35 * fore, w + 35 * fore)
            parts = synth._body_parts(traj[0, 0]) + synth._arm_parts(traj[i])
            for point in probes:
                colour = _colour_seen(point, cam.centre_world, parts)
                if colour is None or colour in skip:
                    continue
                uv, in_front = cam.project(point)
                assert in_front and cam.in_image(uv, margin=20.0)
                hue, sat = _hue_sat(renders[k][i], uv)
                want = _hue_of(colour)
                assert min(abs(hue - want), 180 - abs(hue - want)) < 10 and sat > 60, (
                    f"C{k + 1}",
                    i,
                    colour,
                    hue,
                    sat,
                )
                checked["on the arm" if colour in arm else "hidden"] += 1
        assert checked["on the arm"] >= 5, (f"C{k + 1}", checked)
        hidden += checked["hidden"]
    assert hidden >= 20  # the views behind the subject see the arm hidden by the body


def test_multi_view_clip_is_byte_deterministic(tmp_path: Path) -> None:
    def files(out: str, seed: int) -> dict[str, bytes]:
        synth.write_clip(tmp_path / out, frames=3, seed=seed, views=3)
        return {p.name: p.read_bytes() for p in sorted((tmp_path / out).iterdir())}

    a, b, c = files("a", 5), files("b", 5), files("c", 6)
    assert list(a) == ["clip.json", "clip_C1.avi", "clip_C2.avi", "clip_C3.avi"]
    assert a == b
    assert all(a[name] != c[name] for name in a)


def test_a_motion_that_leaves_a_view_is_refused(tmp_path: Path) -> None:
    # The arm moved 1.2 m away from C1: C1 still sees it, the side view C2 does not.
    traj = synth.arm_trajectory(5, seed=0, motion="frontal") + [0.0, 1200.0, 0.0]
    cams = synth.multi_view_cameras(0, 3)
    synth.check_views(traj, cams[:1])
    with pytest.raises(ValueError, match=r"view C2 of 3 loses the arm: at frame 0 the right_"):
        synth.write_clip(tmp_path / "out", trajectory=traj, views=3)
    assert not (tmp_path / "out").exists()
    synth.write_clip(tmp_path / "one", trajectory=traj)  # one view: as before, no check
    with pytest.raises(ValueError, match="views"):
        synth.write_clip(tmp_path / "bad", frames=3, views=9)


def test_cli_writes_a_multi_view_clip(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = CliRunner().invoke(
        synth_command, [str(out), "--frames", "3", "--views", "3", "--name", "take"]
    )
    assert result.exit_code == 0, result.output
    assert result.output.splitlines() == [str(out / f"take_C{k}.avi") for k in (1, 2, 3)] + [
        str(out / "take.json")
    ]
    data = json.loads((out / "take.json").read_text())
    assert data["schema"] == "jcmm-clip/2" and len(data["views"]) == 3
    assert "--views 3" in CliRunner().invoke(synth_command, ["--help"]).output


@pytest.mark.parametrize("value", ["0", "9", "-1", "two"])
def test_cli_rejects_a_bad_views_count(tmp_path: Path, value: str) -> None:
    result = CliRunner().invoke(synth_command, [str(tmp_path / "out"), "--views", value])
    assert result.exit_code == 2
    assert "'--views'" in _one_error_line(result.output)
    assert not (tmp_path / "out").exists()


def test_cli_and_scene_agree_on_the_most_views() -> None:
    from jcmm_viz.cli import synth as cli_synth

    assert cli_synth.MAX_VIEWS == synth.MAX_VIEWS


# --------------------------------------------------------------------------------------------
# A body that moves (--body lunge / mocap): the chain's root moves as a real subject's does


def test_body_offsets_start_still_and_stay_a_lunge() -> None:
    offsets = synth.body_offsets(150, seed=3)
    assert offsets.shape == (150, 3)
    np.testing.assert_array_equal(offsets[0], 0.0)
    assert np.abs(offsets[:, 0]).max() <= 2 * synth.LUNGE_SIDE_MM
    assert np.abs(offsets[:, 0]).max() > 0.5 * synth.LUNGE_SIDE_MM  # it does go out
    assert np.abs(offsets[:, 1]).max() <= 2 * synth.LUNGE_DEPTH_MM
    assert -synth.LUNGE_DIP_MM <= offsets[:, 2].min() and offsets[:, 2].max() == 0.0
    speed = np.linalg.norm(np.diff(offsets, axis=0), axis=1) * FPS / 1000.0
    assert 0.3 < speed.max() < 0.8  # m/s: a person's lunge, not a jump
    np.testing.assert_array_equal(offsets, synth.body_offsets(150, seed=3))
    assert not np.array_equal(offsets, synth.body_offsets(150, seed=4))
    np.testing.assert_allclose(
        synth.body_offsets(150, seed=3, scale=0.5), offsets * [0.5, 0.5, 0.5]
    )
    with pytest.raises(ValueError, match="frames"):
        synth.body_offsets(0)


def test_a_lunging_clip_moves_the_whole_arm_with_its_shoulder(tmp_path: Path) -> None:
    _, still = synth.write_clip(tmp_path / "still", frames=40, seed=2, motion="frontal")
    _, lunge = synth.write_clip(
        tmp_path / "lunge", frames=40, seed=2, motion="frontal", body="lunge"
    )
    a, b = (json.loads(p.read_text()) for p in (still, lunge))
    gt_still, gt_lunge = np.array(a["ground_truth"]), np.array(b["ground_truth"])
    assert "body" not in a["synth"]
    block = b["synth"]["body"]
    assert block["motion"] == "lunge" and 0 < block["scale"] <= 1.0
    moved = gt_lunge - gt_still  # the same offset for all three joints of a frame
    np.testing.assert_allclose(moved, moved[:, :1].repeat(3, axis=1), atol=1e-9)
    np.testing.assert_allclose(
        moved[:, 0], synth.body_offsets(40, seed=2, scale=block["scale"]), atol=1e-9
    )
    reach = np.linalg.norm(gt_lunge[:, 0] - gt_lunge[0, 0], axis=1).max()
    assert reach == pytest.approx(block["shoulder_reach_mm"], abs=0.1) and reach > 100.0


def test_the_rendered_body_follows_its_shoulder() -> None:
    # The vest's centroid in the image moves as the projected shoulder does.
    traj = synth.arm_trajectory(30, seed=1, motion="frontal")
    traj = traj + synth.body_offsets(30, seed=1)[:, None]
    camera = synth.synth_camera(1)
    frames = list(synth.render_frames(traj, camera, seed=1, noise=0.0))
    vest = np.array(synth.COLOURS["vest"], dtype=np.float64)

    def vest_centre(image: np.ndarray) -> np.ndarray:
        close = np.linalg.norm(image.astype(np.float64) - vest * 0.9, axis=2) < 60.0
        ys, xs = np.nonzero(close)
        return np.array([xs.mean(), ys.mean()])

    # The vest's centre is the chest's, 180 mm medial of the right shoulder and below it.
    chest = traj[:, 0] + [180.0, 0.0, -250.0]
    for k in (10, 20, 29):
        seen = vest_centre(frames[k]) - vest_centre(frames[0])
        uv, _ = camera.project(chest[[0, k]])
        expected = uv[1] - uv[0]
        assert np.linalg.norm(expected) > 5.0
        assert np.linalg.norm(seen - expected) < 4.0, (k, seen, expected)


def test_cli_renders_a_lunge_and_refuses_mocap_without_a_bvh(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = CliRunner().invoke(synth_command, [str(out), "--frames", "12", "--body", "lunge"])
    assert result.exit_code == 0, result.output
    assert json.loads((out / "clip.json").read_text())["synth"]["body"]["motion"] == "lunge"
    result = CliRunner().invoke(synth_command, [str(tmp_path / "m"), "--body", "mocap"])
    assert result.exit_code == 2
    line = _one_error_line(result.output)
    assert "--body" in line and "needs --bvh" in line
    assert not (tmp_path / "m").exists()
    with pytest.raises(ValueError, match="needs a trajectory"):
        synth.write_clip(tmp_path / "x", frames=3, body="mocap")
    with pytest.raises(ValueError, match="unknown body motion"):
        synth.write_clip(tmp_path / "x", frames=3, body="jump")


def test_cli_and_synth_agree_on_the_body_motions() -> None:
    from jcmm_viz.cli.synth import BODY_CHOICES

    assert BODY_CHOICES == synth.BODY_MOTIONS


def test_inspect_regenerates_a_lunging_clip(tmp_path: Path) -> None:
    from jcmm_viz.cli.inspect import _regenerate

    video, sidecar = synth.write_clip(tmp_path / "a", frames=6, seed=5, body="lunge", views=2)
    block = json.loads(sidecar.read_text())["synth"]
    command = _regenerate(block, str(video), str(sidecar))
    assert command == (
        "jcmm-viz synth OUT_DIR --frames 6 --seed 5 --noise 2 --motion mixed --body lunge "
        "--views 2 --name clip"
    )
    args = command.split()[2:]
    args[0] = str(tmp_path / "b")
    assert CliRunner().invoke(synth_command, args).exit_code == 0
    for name in ("clip.json", "clip_C1.avi", "clip_C2.avi"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
