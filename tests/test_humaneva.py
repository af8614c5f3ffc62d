"""HumanEva-I read in place: a miniature HumanEva-I tree (three .cal cameras, an .ofs per
video, a 120 Hz C3D, 60 Hz rendered videos with 5 junk first frames, C1's background video)
read without a sidecar, its sync and skip arithmetic frame by frame, the refusals, and tracking it equal,
bit for bit, to tracking the jcmm-clip/2 sidecar that describes the same trial."""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import warnings
from dataclasses import dataclass
from pathlib import Path

import c3d
import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from test_synth import _colour_seen, _hue_of, _hue_sat

from jcmm_viz import humaneva, synth
from jcmm_viz.camera import Camera
from jcmm_viz.cli.main import cli
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.cues import median_frame, sample_indices
from jcmm_viz.errors import ClipError
from jcmm_viz.pipeline import learn_backgrounds, track

SEED = 3
#: Clip frames rendered (after each video's junk frames).
RENDERED = 24
#: Frames of the 120 Hz motion capture.
MOCAP_FRAMES = 52
#: The .ofs of each camera: IM_ST MC_ST MC_SC. C2's video starts one frame before C1's.
OFS = {"C1": (5, 1.5, 2), "C2": (6, 1.5, 2), "C3": (5, 1.5, 2)}
#: Each video's junk frames (noise) before the rendered ones: C1's video frame 5 and C2's
#: frame 6 are both image frames IM_ST + 1, mocap frame 3.5.
JUNK = {"C1": 5, "C2": 6, "C3": 5}
CAMERAS = ("C1", "C2", "C3")
STEM = "Gestures_1"
#: The C3D's points: the three joints among others, space-padded.
LABELS = ("LFHD", "RSHO", "RCLO", "CLAV_MARKER", "RHUO", "RELB", "RRAO", "RWRA")
#: Frames of C1's background video (the empty scene), the first a junk one.
BACKGROUND_FRAMES = 6


def mocap_motion() -> np.ndarray:
    """The 120 Hz arm motion as the C3D holds it (float32), ``(MOCAP_FRAMES, 3, 3)``."""
    motion = synth.arm_trajectory(MOCAP_FRAMES, seed=SEED, motion="frontal", fps=120.0)
    return motion.astype(np.float32).astype(np.float64)


def at_mocap(positions: np.ndarray, index: float) -> np.ndarray:
    """The documented rule, written out: 1-based ``index``, ``a + (b - a) * f``."""
    low = int(np.floor(index))
    f = index - low
    a = positions[low - 1]
    return a.copy() if f == 0 else a + (positions[low] - a) * f


def points_of(motion: np.ndarray) -> np.ndarray:
    """Every C3D point per frame, ``(F, len(LABELS), 3)``: the joints and unrelated ones."""
    s, e, w = motion[:, 0], motion[:, 1], motion[:, 2]
    return np.stack(
        [
            s + [-300, 0, 250],
            s + [0, 0, 40],
            s,
            s + [-150, 10, -60],
            e,
            e + [0, 30, 0],
            w,
            w + [0, 25, 5],
        ],
        axis=1,
    ).astype(np.float32)


def write_c3d(path: Path, labels, points: np.ndarray, invalid: np.ndarray | None = None) -> None:
    """A 120 Hz C3D of ``points`` ``(F, P, 3)`` (float32, mm); ``invalid`` ``(F, P)`` marks
    points written as missing (residual -1)."""
    writer = c3d.Writer(point_rate=120.0)
    writer.set_point_labels([f"{label:<6}" for label in labels])
    for f in range(points.shape[0]):
        frame = np.zeros((points.shape[1], 5), np.float32)
        frame[:, :3] = points[f]
        if invalid is not None:
            frame[invalid[f], 3] = -1
        writer.add_frames([(frame, np.zeros((0, 0), np.float32))])
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "No analog data found in file."
        writer.write(buffer)
    path.write_bytes(buffer.getvalue())


def cal_text(camera: Camera) -> str:
    """``camera`` as a HumanEva-I .cal: fc, cc, alpha_c, kc, Rc_ext, Tc_ext (exact floats)."""
    K = camera.K
    numbers = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1] / K[0, 0], *camera.dist]
    numbers += [*camera.R.ravel(), *camera.t]
    return "\n".join(repr(float(v)) for v in numbers) + "\n"


@dataclass(frozen=True)
class Tree:
    root: Path
    cameras: tuple[Camera, ...]
    motion: np.ndarray  # the C3D's joints (float32 values)
    rendered: np.ndarray  # the poses of clip frames 0..RENDERED-1

    @property
    def subject(self) -> Path:
        return self.root / "S2"

    def video(self, camera: str = "C1") -> Path:
        return self.subject / "Image_Data" / f"{STEM}_({camera}).avi"

    def ofs(self, camera: str = "C1") -> Path:
        return self.subject / "Sync_Data" / f"{STEM}_({camera}).ofs"

    @property
    def c3d(self) -> Path:
        return self.subject / "Mocap_Data" / f"{STEM}.c3d"

    def background(self, camera: str = "C1") -> Path:
        return self.subject / "Background" / f"Background_1_({camera}).avi"

    def copy(self, to: Path) -> Tree:
        shutil.copytree(self.root, to / "tree")
        return Tree(to / "tree", self.cameras, self.motion, self.rendered)


def expected_gt(motion: np.ndarray, first: float, frames: int) -> np.ndarray:
    """Clip frame i at mocap frame ``first + 2 i``, NaN past the mocap's end."""
    out = np.full((frames, 3, 3), np.nan)
    for i in range(frames):
        m = first + 2 * i
        if m + 1 <= len(motion):
            out[i] = at_mocap(motion, m)
    return out


def make_tree(root: Path) -> Tree:
    """Write the miniature HumanEva-I tree under ``root`` (the ``tree`` fixture of
    conftest.py, shared with the replay tests)."""
    subject = root / "S2"
    for folder in ("Calibration_Data", "Image_Data", "Sync_Data", "Mocap_Data", "Background"):
        (subject / folder).mkdir(parents=True)
    cameras = tuple(synth.multi_view_cameras(SEED, 3))
    motion = mocap_motion()
    rendered = expected_gt(motion, 3.5, RENDERED)
    synth.check_views(rendered, list(cameras))
    write_c3d(subject / "Mocap_Data" / f"{STEM}.c3d", LABELS, points_of(motion))
    renders = synth.render_views(rendered, seed=SEED, noise=2.0, views=3)
    rng = np.random.default_rng(7)
    for name, camera, images in zip(CAMERAS, cameras, renders, strict=True):
        (subject / "Calibration_Data" / f"{name}.cal").write_text(cal_text(camera))
        im_st, mc_st, mc_sc = OFS[name]
        (subject / "Sync_Data" / f"{STEM}_({name}).ofs").write_text(f"{im_st} {mc_st} {mc_sc}\n")
        path = subject / "Image_Data" / f"{STEM}_({name}).avi"
        writer = cv2.VideoWriter(
            str(path), cv2.VideoWriter_fourcc(*"MJPG"), 60.0, camera.image_size
        )
        assert writer.isOpened()
        width, height = camera.image_size
        for _ in range(JUNK[name]):  # the XVID bug's frames: noise
            writer.write(rng.integers(0, 256, (height, width, 3), dtype=np.uint8))
        for image in images:
            writer.write(image)
        writer.release()
    write_background(subject / "Background" / "Background_1_(C1).avi", cameras[0].image_size)
    return Tree(root, cameras, motion, rendered)


def write_background(path: Path, size: tuple[int, int], frames: int = BACKGROUND_FRAMES) -> None:
    """A background video as HumanEva-I ships one per camera: the empty scene (C1's
    backdrop, no body, no arm) with a little noise per frame, the first frame junk."""
    rng = np.random.default_rng(11)
    width, height = size
    scene = synth._background(SEED, size).astype(np.int16)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 60.0, size)
    assert writer.isOpened()
    writer.write(rng.integers(0, 256, (height, width, 3), dtype=np.uint8))
    for _ in range(frames - 1):
        writer.write(np.clip(scene + rng.integers(-2, 3, scene.shape), 0, 255).astype(np.uint8))
    writer.release()


def refused(video: Path, **kwargs) -> str:
    with pytest.raises(ClipError) as info:
        load_clip(video, **kwargs)
    text = str(info.value)
    assert "\n" not in text
    return text


def _same_camera(a: Camera, b: Camera) -> None:
    for name in ("K", "R", "t", "dist"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.image_size == b.image_size


# ---------------------------------------------------------------------------------------------
# Reading a trial in place


def test_a_trial_is_read_in_place_and_says_which_files(tree: Tree) -> None:
    clip = load_clip(tree.video())
    assert [(v.name, v.frame_offset, v.frame_count) for v in clip.views] == [("C1", 5, 29)]
    assert clip.video_path == tree.video() and clip.sidecar_path == tree.c3d
    assert clip.fps == 60.0 and clip.frame_count == RENDERED
    assert clip.skeleton.joints == humaneva.JOINTS
    _same_camera(clip.camera, tree.cameras[0])
    # Clip frame i is video frame 5 + i = image frame 6 + i = mocap frame 3.5 + 2 i.
    np.testing.assert_array_equal(clip.ground_truth, tree.rendered)
    assert not clip.ground_truth.flags.writeable
    used = [note.split(" (")[0] for note in clip.notes]
    assert used == [
        f"HumanEva-I in place: {tree.video()}",
        f"HumanEva-I in place: {tree.subject / 'Calibration_Data' / 'C1.cal'}",
        f"HumanEva-I in place: {tree.ofs()}",
        f"HumanEva-I in place: {tree.background()}",
        f"HumanEva-I in place: {tree.c3d}",
    ]
    assert clip.notes[3].endswith("(background of view C1: the median of its frames)")
    assert clip.views[0].background_path == tree.background()
    assert "RCLO" in clip.notes[-1] and "120 Hz" in clip.notes[-1]
    assert "im_st 5, mc_st 1.5, mc_sc 2" in clip.notes[2]
    digest = {
        "video": hashlib.sha256(tree.video().read_bytes()).hexdigest(),
        "sidecar": hashlib.sha256(tree.c3d.read_bytes()).hexdigest(),
        # The background video the foreground cue reads: a replay must see the same one.
        "backgrounds": {"C1": hashlib.sha256(tree.background().read_bytes()).hexdigest()},
    }
    assert clip.sha256() == digest
    # The .c3d given as the sidecar (what a recording stores, so replay finds it): the same.
    again = load_clip(tree.video(), tree.c3d)
    np.testing.assert_array_equal(again.ground_truth, clip.ground_truth)
    assert [(v.name, v.video_path, v.frame_offset) for v in again.views] == [
        (v.name, v.video_path, v.frame_offset) for v in clip.views
    ]
    _same_camera(again.camera, clip.camera)


def test_the_sync_and_the_skip_frame_by_frame(tree: Tree) -> None:
    sync = humaneva.read_ofs(tree.ofs("C2"))
    assert (sync.im_st, sync.mc_st, sync.mc_sc) == (6.0, 1.5, 2.0)
    # 0-based video frame v is image frame v + 1: C2's video frame 5 is image 6 = mocap 1.5.
    assert sync.mocap_index(5) == 1.5 and sync.mocap_index(6) == 3.5
    assert humaneva.read_ofs(tree.ofs("C1")).mocap_index(5) == 3.5

    clip = load_clip(tree.video(), views=["C1", "C2", "C3"])
    assert [(v.name, v.frame_offset) for v in clip.views] == [("C1", 5), ("C2", 6), ("C3", 5)]
    assert clip.frame_count == RENDERED

    kept = load_clip(tree.video(), views=["C1", "C2", "C3"], keep_first_frames=True)
    # The first kept frame with ground truth: C1's video frame 4 (image 5 = mocap 1.5);
    # its video frame 3 is mocap -0.5, before the capture.
    assert [(v.name, v.frame_offset) for v in kept.views] == [("C1", 4), ("C2", 5), ("C3", 4)]
    assert kept.frame_count == RENDERED + 1
    np.testing.assert_array_equal(kept.ground_truth, expected_gt(tree.motion, 1.5, RENDERED + 1))
    np.testing.assert_array_equal(kept.ground_truth[1:], clip.ground_truth)
    np.testing.assert_array_equal(kept.ground_truth[0], at_mocap(tree.motion, 1.5))
    # Clip frame 0 kept is a junk (noise) frame in every view; skipped, the rendered scene.
    (_, junk), (_, scene) = next(kept.view_frames(0, 1)), next(clip.view_frames(0, 1))
    assert all(_grain(image) > 30 for image in junk)
    assert all(_grain(image) < 5 for image in scene)


def _grain(image: np.ndarray) -> float:
    """Mean step between neighbouring pixels: about 58 for a noise frame, 1-2 rendered."""
    return float(np.abs(np.diff(image.astype(np.int16), axis=1)).mean())


def test_interpolation_needs_both_neighbours() -> None:
    positions = np.arange(4 * 3 * 3, dtype=np.float64).reshape(4, 3, 3)
    positions[2, 1] = np.nan  # mocap frame 3 lacks joint 1
    out = humaneva.interpolate(positions, [1.0, 1.25, 2.5, 3.0, 3.5, 4.0, 0.5, 4.5])
    np.testing.assert_array_equal(out[0], positions[0])
    np.testing.assert_array_equal(out[1], positions[0] + (positions[1] - positions[0]) * 0.25)
    assert np.isnan(out[2, 1]).all() and np.isfinite(out[2, [0, 2]]).all()
    assert np.isnan(out[3, 1]).all() and np.isfinite(out[3, [0, 2]]).all()
    assert np.isnan(out[4, 1]).all()
    np.testing.assert_array_equal(out[5], positions[3])  # a whole index needs one frame
    assert np.isnan(out[6]).all() and np.isnan(out[7]).all()  # outside frames 1..4


def test_projected_ground_truth_lands_on_the_rendered_arm(tree: Tree) -> None:
    """In every view, through the .cal camera and at the clip frame the sync names, the
    ground truth lands where the 3D scene is seen: on the sleeve, skin or glove around each
    joint, or on the body part hiding it from that camera."""
    clip = load_clip(tree.video(), views=["C1", "C2", "C3"])
    gt = clip.ground_truth
    arm = {synth.COLOURS[k] for k in ("sleeve", "skin", "glove")}
    skip = {synth.COLOURS["trousers"], synth.COLOURS["hair"]}
    checked = {name: 0 for name in CAMERAS}
    for i, images in clip.view_frames(0, RENDERED):
        if i % 3:
            continue
        s, e, w = gt[i]
        up, fore = (s - e) / np.linalg.norm(s - e), (w - e) / np.linalg.norm(w - e)
        probes = (s, e, w, e + 40 * up, e + 50 * fore, w - 35 * fore, w + 35 * fore)
        parts = synth._body_parts(gt[0, 0]) + synth._arm_parts(gt[i])
        for view, image in zip(clip.views, images, strict=True):
            for point in probes:
                colour = _colour_seen(point, view.camera.centre_world, parts)
                if colour is None or colour in skip:
                    continue
                uv, _ = view.camera.project(point)
                hue, sat = _hue_sat(image, uv)
                want = _hue_of(colour)
                assert min(abs(hue - want), 180 - abs(hue - want)) < 10 and sat > 60, (
                    view.name,
                    i,
                    colour,
                    hue,
                    sat,
                )
                checked[view.name] += colour in arm
    assert all(n >= 5 for n in checked.values()), checked


# ---------------------------------------------------------------------------------------------
# Markers and the joint mapping


def test_a_missing_marker_leaves_that_joint_unknown(tree: Tree, tmp_path: Path) -> None:
    copy = tree.copy(tmp_path)
    invalid = np.zeros((MOCAP_FRAMES, len(LABELS)), bool)
    invalid[19, LABELS.index("RRAO")] = True  # mocap frame 20: clip frame 8 is 19.5
    points = points_of(tree.motion)
    points[29, LABELS.index("RHUO")] = 0.0  # mocap frame 30, zeros (the toolkit's missing)
    write_c3d(copy.c3d, LABELS, points, invalid)
    gt = load_clip(copy.video()).ground_truth
    unknown = [
        (int(f), humaneva.JOINTS[j]) for f, j in zip(*np.nonzero(np.isnan(gt[..., 0])), strict=True)
    ]
    assert unknown == [(8, "right_wrist"), (13, "right_elbow")]
    known = np.isfinite(gt)
    np.testing.assert_array_equal(gt[known], tree.rendered[known])


def test_tracking_starts_at_the_first_frame_with_every_joint(tree: Tree, tmp_path: Path) -> None:
    copy = tree.copy(tmp_path)
    invalid = np.zeros((MOCAP_FRAMES, len(LABELS)), bool)
    invalid[3, LABELS.index("RCLO")] = True  # mocap frame 4: image frame 6 (3.5) lacks it
    write_c3d(copy.c3d, LABELS, points_of(tree.motion), invalid)
    clip = load_clip(copy.video(), views=["C1", "C2"])
    assert [(v.name, v.frame_offset) for v in clip.views] == [("C1", 6), ("C2", 7)]
    np.testing.assert_array_equal(clip.ground_truth, tree.rendered[1:])


def test_a_point_the_c3d_lacks_is_named(tree: Tree, tmp_path: Path) -> None:
    copy = tree.copy(tmp_path)
    keep = [k for k, label in enumerate(LABELS) if label != "RRAO"]
    write_c3d(copy.c3d, [LABELS[k] for k in keep], points_of(tree.motion)[:, keep])
    text = refused(copy.video())
    assert text.startswith(f"{copy.c3d}: no point 'RRAO' (right_wrist")
    assert "--joint-map" in text
    # A mapping file names other points: one label, or several to average.
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({"right_wrist": "RWRA", "right_elbow": ["RHUO", "RELB"]}))
    clip = load_clip(copy.video(), joint_map=mapping)
    points = points_of(tree.motion).astype(np.float64)
    wrist = np.array(
        [at_mocap(points[:, LABELS.index("RWRA")], 3.5 + 2 * i) for i in range(RENDERED)]
    )
    np.testing.assert_array_equal(clip.ground_truth[:, 2], wrist)
    elbow = (points[:, LABELS.index("RHUO")] + points[:, LABELS.index("RELB")]) / 2
    np.testing.assert_allclose(clip.ground_truth[5, 1], at_mocap(elbow, 13.5), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(clip.ground_truth[:, 0], tree.rendered[:, 0])
    assert f"HumanEva-I in place: {mapping} (joint mapping)" in clip.notes
    assert "right_elbow = RHUO + RELB" in clip.notes[-1]
    mapping.write_text(json.dumps({"right_wrist": " NOPE  "}))
    assert "no point 'NOPE' (right_wrist, from map.json)" in refused(
        copy.video(), joint_map=mapping
    )
    mapping.write_text(json.dumps({"right_wirst": "RWRA"}))
    assert refused(copy.video(), joint_map=mapping) == (
        f"{mapping}: unknown joint 'right_wirst' (did you mean 'right_wrist'?); the joints are "
        f"right_shoulder, right_elbow, right_wrist"
    )
    mapping.write_text(json.dumps({"right_wrist": []}))
    assert "right_wrist must be a C3D point label" in refused(copy.video(), joint_map=mapping)


# ---------------------------------------------------------------------------------------------
# Refusals


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("5 1.5\n", "holds three numbers IM_ST MC_ST MC_SC"),
        ("5 x 2\n", "MC_ST is 'x', not a number"),
        ("5 1.5 0\n", "MC_SC is 0"),
        ("5 1.5 nan\n", "MC_SC is nan; every number must be finite"),
        ("5 900 2\n", "at mocap frames 902..950 (im_st 5, mc_st 900, mc_sc 2)"),
    ],
)
def test_a_wrong_ofs_is_refused_naming_it(tree: Tree, tmp_path: Path, text, reason) -> None:
    copy = tree.copy(tmp_path)
    copy.ofs("C2").write_text(text)
    message = refused(copy.video(), views=["C1", "C2"])
    assert message.startswith(f"{copy.ofs('C2')}: ") and reason in message, message
    if "900" in text:
        assert "a wrong .ofs (or another trial's)" in message


def test_views_at_other_rates_or_out_of_step(tree: Tree, tmp_path: Path) -> None:
    copy = tree.copy(tmp_path)
    copy.ofs("C3").write_text("5 1.5 2.5\n")
    message = refused(copy.video(), views=["C1", "C3"])
    assert message.startswith(f"{copy.ofs('C3')}: MC_SC is 2.5, but {STEM}_(C1).ofs")
    copy.ofs("C3").write_text("5 1.9 2\n")  # C3 0.2 frames after C1
    clip = load_clip(copy.video(), views=["C1", "C3"])
    assert [v.frame_offset for v in clip.views] == [5, 5]
    assert any(n.startswith(f"{copy.ofs('C3')}: view C3's frames fall") for n in clip.notes)


def test_missing_files_are_named(tree: Tree, tmp_path: Path) -> None:
    copy = tree.copy(tmp_path)
    assert refused(copy.video(), views=["C1", "C4"]) == (
        f"{copy.video('C4')}: video not found (view C4 of the HumanEva-I trial S2 Gestures 1); "
        f"the trial's videos are C1, C2, C3"
    )
    (copy.subject / "Calibration_Data" / "C2.cal").unlink()
    message = refused(copy.video(), views=["C2"])
    assert message.startswith(
        f"{copy.subject / 'Calibration_Data' / 'C2.cal'}: camera file not found"
    )
    copy.ofs("C3").unlink()
    assert refused(copy.video("C3")) == f"{copy.ofs('C3')}: sync file not found"
    copy.c3d.unlink()
    assert refused(copy.video()) == f"{copy.c3d}: motion capture not found"
    copy.c3d.write_bytes(b"not a c3d file at all" * 40)
    assert refused(copy.video()).startswith(f"{copy.c3d}: cannot read as a C3D file")


def test_calibration_data_in_capitals(tree: Tree, tmp_path: Path) -> None:
    copy = tree.copy(tmp_path)
    (copy.subject / "Calibration_Data").rename(copy.subject / "Calibration_DATA")
    clip = load_clip(copy.video(), views=["C1", "C2", "C3"])
    assert len(clip.views) == 3
    for view, camera in zip(clip.views, tree.cameras, strict=True):
        _same_camera(view.camera, camera)
    assert (
        f"HumanEva-I in place: {copy.subject / 'Calibration_DATA' / 'C2.cal'} (camera of view C2)"
        in clip.notes
    )


def _decoded(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while (item := cap.read())[0]:
        frames.append(item[1])
    cap.release()
    return frames


def test_a_cameras_background_video_is_its_background(tree: Tree) -> None:
    clip = load_clip(tree.video(), views=["C1", "C2", "C3"])
    assert [v.background_path for v in clip.views] == [tree.background(), None, None]
    backgrounds = [n for n in clip.notes if "(background of view" in n]
    assert backgrounds == [
        f"HumanEva-I in place: {tree.background()} (background of view C1: the median of its "
        f"frames)"
    ]
    config = preset("robust", background_frames=5)
    first, second, _ = learn_backgrounds(clip, config)
    decoded = _decoded(tree.background())
    assert len(decoded) == BACKGROUND_FRAMES
    wanted = [decoded[i] for i in sample_indices(BACKGROUND_FRAMES, 5)]
    np.testing.assert_array_equal(first.image, median_frame(wanted))
    assert first.known.all()
    # The junk first frame is outvoted: the median is the empty scene, to the noise and the
    # MJPG compression (whose error reaches some 25 at the sharpest edges).
    scene = synth._background(SEED, tree.cameras[0].image_size).astype(np.int16)
    error = np.abs(first.image.astype(np.int16) - scene)
    assert error.mean() < 2 and np.percentile(error, 99) < 10, error.mean()
    # C2 has none, and the body stands still (it would be in the median): no background.
    assert second is None


def test_the_background_folder_is_found_in_the_subject_or_beside_it(tree, tmp_path) -> None:
    copy = tree.copy(tmp_path)
    # The lowest-numbered background of the camera, whatever the capitals.
    (copy.subject / "Background").rename(copy.subject / "BACKGROUND")
    shutil.copy(copy.subject / "BACKGROUND" / "Background_1_(C1).avi",
                copy.subject / "BACKGROUND" / "background_2_(c1).avi")  # fmt: skip
    (copy.subject / "BACKGROUND" / "Background_1_(C1).avi").rename(
        copy.subject / "BACKGROUND" / "Background_3_(C1).avi"
    )
    clip = load_clip(copy.video())
    assert clip.views[0].background_path == copy.subject / "BACKGROUND" / "background_2_(c1).avi"
    # At the top of the dataset, beside S2 (one set for every subject).
    (copy.subject / "BACKGROUND").rename(copy.root / "Background")
    clip = load_clip(copy.video())
    assert clip.views[0].background_path == copy.root / "Background" / "background_2_(c1).avi"
    # None anywhere: none used, nothing said.
    shutil.rmtree(copy.root / "Background")
    clip = load_clip(copy.video())
    assert clip.views[0].background_path is None
    assert not any("(background of view" in note for note in clip.notes)


def test_a_broken_background_video_is_named(tree: Tree, tmp_path: Path) -> None:
    copy = tree.copy(tmp_path)
    where = "(the background video of view C1)"
    copy.background().write_bytes(b"not a video" * 50)
    message = refused(copy.video())
    assert message.startswith(f"{copy.background()}: cannot open the background as an image")
    assert message.endswith(where)
    write_background(copy.background(), (320, 240))
    assert refused(copy.video()) == (
        f"{copy.background()}: the background video's frame 0 is 320x240 pixels, not the "
        f"camera's image_size [640, 480] (width, height) {where}"
    )


def test_the_in_place_options_need_a_trial(tree: Tree, make_clip, tmp_path: Path) -> None:
    files = make_clip(3)
    message = refused(files.video, keep_first_frames=True)
    assert message.startswith(f"{files.video}: keep_first_frames and joint_map")
    # A video beside its sidecar is a sidecar clip even in an Image_Data folder.
    copy = tree.copy(tmp_path)
    other = copy.subject / "Image_Data" / "Box_1_(C1).avi"
    shutil.copy(files.video, other)
    files.data["video"] = other.name
    other.with_suffix(".json").write_text(json.dumps(files.data))
    assert load_clip(other).sidecar_path == other.with_suffix(".json")
    # Outside a HumanEva-I tree a video without a sidecar is refused as before.
    files.sidecar.unlink()
    assert "sidecar not found" in refused(files.video)
    assert "not a HumanEva-I trial video" in refused(files.video, sidecar=copy.c3d)


# ---------------------------------------------------------------------------------------------
# Tracking in place = tracking the equivalent sidecar


def _sidecar_of_the_trial(tree: Tree) -> Path:
    """The jcmm-clip/2 sidecar describing the trial as read in place: each view's video and
    camera, the frame_offset the skip and sync give, the ground truth synced by hand."""
    gt = tree.rendered
    data = {
        "schema": "jcmm-clip/2",
        "fps": 60.0,
        "units": "mm",
        "views": [
            {
                "name": name,
                "video": str(tree.video(name).relative_to(tree.root)),
                "camera": camera.as_json(),
                "frame_offset": JUNK[name],
                **(
                    {"background": str(tree.background(name).relative_to(tree.root))}
                    if tree.background(name).exists()
                    else {}
                ),
            }
            for name, camera in zip(CAMERAS, tree.cameras, strict=True)
        ],
        "joints": list(humaneva.JOINTS),
        "parents": list(humaneva.PARENTS),
        "ground_truth": [
            [None if np.isnan(p).any() else p.tolist() for p in frame] for frame in gt
        ],
    }
    path = tree.root / "trial.json"
    path.write_text(json.dumps(data, allow_nan=False))
    return path


@pytest.mark.parametrize("views", [["C1"], ["C1", "C2", "C3"]])
def test_tracking_in_place_equals_tracking_the_sidecar(tree: Tree, views) -> None:
    in_place = load_clip(tree.video(), views=views)
    described = load_clip(_sidecar_of_the_trial(tree), views=views)
    assert [(v.name, v.frame_offset) for v in in_place.views] == [
        (v.name, v.frame_offset) for v in described.views
    ]
    np.testing.assert_array_equal(in_place.ground_truth, described.ground_truth)
    config = preset("robust", particles=30, seed=4)
    a = list(track(in_place, config))
    b = list(track(described, config))
    assert len(a) == len(b) == RENDERED
    for (x, image_x), (y, image_y) in zip(a, b, strict=True):
        assert x.frame == y.frame
        np.testing.assert_array_equal(x.estimate, y.estimate)
        np.testing.assert_array_equal(x.estimate_px, y.estimate_px)
        np.testing.assert_array_equal(x.ground_truth, y.ground_truth)
        for px, py in zip(np.atleast_1d(image_x), np.atleast_1d(image_y), strict=True):
            np.testing.assert_array_equal(px, py)
    # ... and it tracks: the wrist within 60 mm on average.
    error = [np.linalg.norm(e.estimate[2] - e.ground_truth[2]) for e, _ in a[1:]]
    assert np.mean(error) < 60, error


# ---------------------------------------------------------------------------------------------
# The command line


def test_track_reads_a_trial_in_place(tree: Tree, tmp_path: Path) -> None:
    runner = CliRunner()
    args = ["track", str(tree.video()), "--views", "C1,C2,C3", "-n", "20", "--frames", "0:4"]
    result = runner.invoke(cli, args)
    assert result.exit_code == 0, result.output + result.stderr
    notes = [line for line in result.stderr.splitlines() if line.startswith("note: HumanEva-I")]
    assert len(notes) == 3 * 3 + 1 + 1  # per view its video, .cal and .ofs; C1's background; .c3d
    assert f"note: HumanEva-I in place: {tree.c3d} (ground truth" in result.stderr
    assert "frames=4" in result.stdout
    result = runner.invoke(cli, [*args, "--keep-first-frames"])
    assert result.exit_code == 0, result.stderr
    assert "clip frame 0 is video frame 4; the first frames kept" in result.stderr
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({"right_wrist": "NOPE"}))
    result = runner.invoke(cli, [*args, "--joint-map", str(mapping)])
    assert result.exit_code == 1
    assert f"Error: {tree.c3d}: no point 'NOPE' (right_wrist, from map.json)" in result.stderr
    result = runner.invoke(cli, [*args, "--joint-map", str(tmp_path / "none.json")])
    assert result.exit_code == 2 and "joint mapping file not found" in result.stderr


def test_record_a_trial_in_place(tree: Tree, tmp_path: Path) -> None:
    out = tmp_path / "run.rrd"
    result = CliRunner().invoke(
        cli, [str(tree.video()), "-o", str(out), "--no-video", "-n", "20", "--frames", "0:3"]
    )
    assert result.exit_code == 0, result.output + result.stderr
    assert out.is_file()
    # The recording stores the .c3d as the clip's sidecar: replay reads the trial in place.
    result = CliRunner().invoke(cli, ["replay", str(out)])
    assert result.exit_code == 0, result.output + result.stderr
    assert result.stdout.strip() == "identical"
