"""BVH parsing, forward kinematics and the right arm from real CMU motion capture.

The data used in this project was obtained from mocap.cs.cmu.edu. The database was created
with funding from NSF EIA-0196217. The files are read from ``../shared/data/mocap/`` (or
``$JCMM_MOCAP_DIR``); the tests that need them skip when the folder is absent. The parser's
error and kinematics tests use small hand-written BVH texts and always run.
"""

from __future__ import annotations

import functools
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from jcmm_viz import bvh, scene, synth
from jcmm_viz.cli.synth import synth as synth_command
from jcmm_viz.errors import ClipError

FPS = 25.0
UPPER_ARM_MM = 252.1  # README: 25.21 cm
FOREARM_MM = 257.1  # README: 25.71 cm


def test_the_reader_does_not_import_the_renderer(fresh_python) -> None:
    # In a fresh interpreter: the test session has imported synth long since. Placing an
    # arm in the scene must not need the renderer either.
    code = (
        "import jcmm_viz.bvh, sys; assert 'jcmm_viz.synth' not in sys.modules; "
        "import numpy as np; jcmm_viz.bvh.arm_for_camera(np.ones((2, 3, 3)), [0.0, -1.0, 0.0]); "
        "assert 'jcmm_viz.synth' not in sys.modules"
    )
    done = fresh_python(code)
    assert done.returncode == 0, done.stderr


def test_the_scene_is_the_renderers() -> None:
    # bvh places arms in the scene synth renders: the same shoulder and camera.
    assert synth.SHOULDER is scene.SHOULDER
    assert synth.synth_camera is scene.synth_camera


def _mocap_dir() -> Path | None:
    candidates = [bvh.mocap_dir()]
    if not os.environ.get("JCMM_MOCAP_DIR"):
        # A non-editable install moves bvh.py; the checkout's own neighbour still counts.
        candidates.append(Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap")
    for folder in candidates:
        if all((folder / name).is_file() for name in bvh.MOCAP_FILES.values()):
            return folder
    return None


MOCAP = _mocap_dir()
needs_mocap = pytest.mark.skipif(
    MOCAP is None,
    reason=f"CMU mocap BVH files not found in {bvh.mocap_dir()} (set JCMM_MOCAP_DIR to the folder "
    "holding cmu_02_05_punch_strike.bvh and cmu_02_06_lift_arm.bvh)",
)


def _path(key: str) -> Path:
    assert MOCAP is not None
    return MOCAP / bvh.MOCAP_FILES[key]


@functools.cache
def _load(key: str) -> bvh.Bvh:
    """Each file parsed once per session (a Bvh caches its forward kinematics)."""
    return bvh.read_bvh(_path(key))


@pytest.fixture
def punch() -> bvh.Bvh:
    return _load("02_05")


@pytest.fixture
def lift() -> bvh.Bvh:
    return _load("02_06")


def _bones(arm: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(arm, axis=1), axis=2)


# --------------------------------------------------------------------------------------------
# The real files


@needs_mocap
@pytest.mark.parametrize(("key", "frames"), [("02_05", 927), ("02_06", 1118)])
def test_parse_the_cmu_files(key: str, frames: int) -> None:
    data = _load(key)
    assert len(data.joints) == 100
    assert data.channel_count == 303
    assert data.motion.shape == (frames, 303)
    assert data.frames == frames
    assert data.frame_time == pytest.approx(1 / 60, abs=1e-5)
    root = data.joints[0]
    assert root.parent is None and root.name == "CC_Base_Hip"
    assert root.channels == ("Xposition", "Yposition", "Zposition") + bvh._ROTATION[::-1]
    assert all(j.channels == ("Zrotation", "Yrotation", "Xrotation") for j in data.joints[1:])
    assert all(j.parent is not None and j.parent < i for i, j in enumerate(data.joints) if i)


@needs_mocap
def test_right_arm_chain(punch: bvh.Bvh) -> None:
    chain = punch.chain("CC_Base_R_Hand")
    assert chain[0] == "CC_Base_Hip"
    assert chain[-4:] == ("CC_Base_R_Clavicle", *bvh.ARM_JOINTS)
    for parent, child in zip(bvh.ARM_JOINTS, bvh.ARM_JOINTS[1:], strict=False):
        assert punch.joints[punch.joints[punch.index(child)].parent].name == parent
    # Twist bones (UpperarmTwist01 > UpperarmTwist02, ...) branch off: none is on the chain.
    assert not any("Twist" in name for name in chain)
    twist = punch.index("CC_Base_R_UpperarmTwist01")
    assert punch.joints[twist].parent == punch.index("CC_Base_R_Upperarm")


@needs_mocap
@pytest.mark.parametrize("key", ["02_05", "02_06"])
def test_bone_lengths_are_constant_and_as_documented(key: str) -> None:
    data = _load(key)
    arm = bvh.to_mm_z_up(data.positions(bvh.ARM_JOINTS))
    lengths = _bones(arm)
    assert np.ptp(lengths, axis=0).max() < 0.1
    np.testing.assert_allclose(lengths.mean(axis=0), [UPPER_ARM_MM, FOREARM_MM], atol=0.1)


@needs_mocap
def test_punch_wrist_speed_relative_to_the_shoulder(punch: bvh.Bvh) -> None:
    arm = bvh.load_arm(punch, fps=punch.fps)  # every source frame, shoulder pinned
    assert arm.shape == (927, 3, 3)
    speed = np.linalg.norm(np.diff(arm[:, 2] - arm[:, 0], axis=0), axis=1) * punch.fps / 1000
    assert np.median(speed) == pytest.approx(0.66, rel=0.15)
    assert speed.max() == pytest.approx(1.6, rel=0.15)


@needs_mocap
def test_lift_hand_height(lift: bvh.Bvh) -> None:
    hand = bvh.to_mm_z_up(lift.positions(["CC_Base_R_Hand"]))[:, 0]
    assert hand[:, 2].min() == pytest.approx(200.0, abs=30.0)
    assert hand[:, 2].max() == pytest.approx(2120.0, abs=30.0)
    # The same joint through load_arm without pinning, at the source rate.
    arm = bvh.load_arm(lift, fps=lift.fps, pin_shoulder=False)
    np.testing.assert_allclose(arm[:, 2], hand, atol=1e-9)


@needs_mocap
def test_resampling_to_25_fps_keeps_bones_and_time_span(punch: bvh.Bvh) -> None:
    src = bvh.to_mm_z_up(punch.positions(bvh.ARM_JOINTS))
    arm = bvh.load_arm(punch, fps=FPS, pin_shoulder=False)
    span = punch.duration
    assert arm.shape == (math.floor(span * FPS) + 1, 3, 3) == (386, 3, 3)
    assert span - 1 / FPS < (arm.shape[0] - 1) / FPS <= span
    lengths = _bones(arm)
    np.testing.assert_allclose(lengths, [[UPPER_ARM_MM, FOREARM_MM]] * len(arm), atol=0.1)
    # Frame k is at k / 25 s, i.e. source frame k / 25 / frame_time (the file's 0.016667 s).
    np.testing.assert_allclose(arm[0], src[0], atol=1e-9)
    for k in (1, 5, 200):
        x = k / FPS / punch.frame_time
        i, w = int(x), x - int(x)
        # A linear blend of the two neighbours (up to the bone-length restoration, < 0.5 mm).
        np.testing.assert_allclose(arm[k], (1 - w) * src[i] + w * src[i + 1], atol=0.5)
    np.testing.assert_allclose(arm[5], src[12], atol=0.01)  # 0.2 s ~ source frame 12
    # Interpolated, not subsampled: not equal to either neighbour.
    assert np.abs(arm[1, 2] - src[2, 2]).max() > 0.1 and np.abs(arm[1, 2] - src[3, 2]).max() > 0.1
    # A window: start_s and frames.
    part = bvh.load_arm(punch, fps=FPS, start_s=2.0, frames=10, pin_shoulder=False)
    np.testing.assert_allclose(part, arm[50:60], atol=1e-9)
    with pytest.raises(ClipError, match="at most 336 frames"):
        bvh.load_arm(punch, fps=FPS, start_s=2.0, frames=400)


@needs_mocap
def test_pin_shoulder_removes_only_the_shoulder_translation(punch: bvh.Bvh) -> None:
    free = bvh.load_arm(punch, pin_shoulder=False)
    pinned = bvh.load_arm(punch)
    assert np.ptp(free[:, 0], axis=0).max() > 50.0  # the real shoulder moves
    np.testing.assert_allclose(pinned[:, 0], np.broadcast_to(free[0, 0], (len(free), 3)))
    np.testing.assert_allclose(pinned - pinned[:, :1], free - free[:, :1], atol=1e-9)


@needs_mocap
@pytest.mark.parametrize("key", ["02_05", "02_06"])
def test_arm_for_camera_faces_the_synthetic_camera(key: str) -> None:
    data = _load(key)
    facing = bvh.subject_facing(data)
    names = data.names
    pos = bvh.to_mm_z_up(data.positions())[0]
    eyes = (pos[names.index("CC_Base_R_Eye")] + pos[names.index("CC_Base_L_Eye")]) / 2
    look = eyes - pos[names.index("CC_Base_Head")]
    assert look[:2] @ facing[:2] > 0.8 * np.linalg.norm(look[:2])  # the face agrees
    hips = pos[names.index("CC_Base_R_Thigh")] - pos[names.index("CC_Base_L_Thigh")]
    assert np.cross([0.0, 0.0, 1.0], hips)[:2] @ facing[:2] > 0.9 * np.linalg.norm(hips[:2])

    arm = bvh.load_arm(data, frames=50)
    placed = bvh.arm_for_camera(arm, facing, camera=synth.synth_camera(0), source="x.bvh")
    np.testing.assert_allclose(placed[0, 0], synth.SHOULDER, atol=1e-9)
    np.testing.assert_allclose(_bones(placed), _bones(arm), atol=1e-9)
    # The left shoulder, carried along, ends on the subject's left (+x) at the same height.
    left = bvh.to_mm_z_up(data.positions([bvh.LEFT_SHOULDER]))[0, 0]
    both = bvh.arm_for_camera(np.stack([arm[0, 0], left, left])[None], facing)[0]
    across = both[1] - both[0]
    assert across[0] > 0.95 * np.linalg.norm(across)
    np.testing.assert_allclose(bvh.camera_arm(data, frames=50), placed)


@needs_mocap
def test_check_in_view_reports_an_arm_out_of_the_image(punch: bvh.Bvh) -> None:
    camera = synth.synth_camera(0)
    arm = bvh.camera_arm(punch, frames=20)
    bvh.check_in_view(arm, camera)
    away = arm.copy()
    away[7:, 1:] += [3000.0, 0.0, 0.0]
    with pytest.raises(ClipError, match=r"^x\.bvh: frame 7 .*elbow projects to .* outside"):
        bvh.check_in_view(away, camera, source="x.bvh")
    behind = arm.copy()
    behind[3:, 2] += [0.0, -4000.0, 0.0]
    with pytest.raises(ClipError, match="frame 3 .*wrist is .* not in front"):
        bvh.check_in_view(behind, camera)


# --------------------------------------------------------------------------------------------
# The parser and the kinematics on hand-written files (no mocap needed)

TINY = """\
HIERARCHY
ROOT hips
{
\tOFFSET 0.0 90.0 0.0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
\tJOINT upper
\t{
\t\tOFFSET 10.0 20.0 0.0
\t\tCHANNELS 3 Xrotation Zrotation Yrotation
\t\tJOINT lower
\t\t{
\t\t\tOFFSET 0.0 -30.0 0.0
\t\t\tCHANNELS 3 Yrotation Xrotation Zrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0.0 -25.0 0.0
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.0333333
1.0 2.0 3.0 10.0 20.0 30.0 40.0 50.0 60.0 -70.0 80.0 -90.0
0 0 0 0 0 0 0 0 0 0 0 0
-5.0 0.5 7.0 170.0 -45.0 95.0 0.0 -120.0 33.0 12.0 -8.0 179.0
"""


def _rot(axis: str, degrees: float) -> np.ndarray:
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    return {
        "X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def _naive_positions(data: bvh.Bvh) -> np.ndarray:
    """One frame at a time, one joint at a time: the reference for the vectorised FK."""
    out = np.zeros((data.frames, len(data.joints), 3))
    for f in range(data.frames):
        rotations = []
        for i, joint in enumerate(data.joints):
            values = data.motion[f, joint.first_channel : joint.first_channel + len(joint.channels)]
            local_r = np.eye(3)
            local_t = joint.offset.copy()
            for name, value in zip(joint.channels, values, strict=True):
                if name.endswith("position"):
                    local_t["XYZ".index(name[0])] += value
                else:
                    local_r = local_r @ _rot(name[0], value)
            if joint.parent is None:
                rotations.append(local_r)
                out[f, i] = local_t
            else:
                rotations.append(rotations[joint.parent] @ local_r)
                out[f, i] = out[f, joint.parent] + rotations[joint.parent] @ local_t
    return out


def test_parse_a_small_file() -> None:
    data = bvh.parse_bvh(TINY, "tiny.bvh")
    assert data.names == ("hips", "upper", "lower")
    assert [j.parent for j in data.joints] == [None, 0, 1]
    assert [j.first_channel for j in data.joints] == [0, 6, 9]
    assert data.joints[1].channels == ("Xrotation", "Zrotation", "Yrotation")
    np.testing.assert_array_equal(data.joints[2].end_site, [0.0, -25.0, 0.0])
    assert data.joints[0].end_site is None
    assert data.frame_time == pytest.approx(1 / 30, rel=1e-5)
    assert data.motion.shape == (3, 12)
    assert data.chain("lower") == ("hips", "upper", "lower")


def test_forward_kinematics_follows_the_channel_order() -> None:
    data = bvh.parse_bvh(TINY, "tiny.bvh")
    pos = data.positions()
    np.testing.assert_allclose(pos, _naive_positions(data), atol=1e-9)
    # Frame 1 is the rest pose: offsets only (root offset plus zero translation).
    np.testing.assert_allclose(pos[1], [[0, 90, 0], [10, 110, 0], [10, 80, 0]], atol=1e-12)
    # Frame 0 by hand: hips at offset + position, rotated Rz Ry Rx (its channel order).
    r_hips = _rot("Z", 10.0) @ _rot("Y", 20.0) @ _rot("X", 30.0)
    r_upper = r_hips @ _rot("X", 40.0) @ _rot("Z", 50.0) @ _rot("Y", 60.0)
    np.testing.assert_allclose(pos[0, 0], [1.0, 92.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(pos[0, 1], pos[0, 0] + r_hips @ [10.0, 20.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pos[0, 2], pos[0, 1] + r_upper @ [0.0, -30.0, 0.0], atol=1e-12)
    # Another order gives another answer: the order is honoured, not assumed.
    swapped = bvh.parse_bvh(
        TINY.replace("3 Xrotation Zrotation Yrotation", "3 Zrotation Yrotation Xrotation"), "b"
    )
    assert np.abs(swapped.positions()[0, 2] - pos[0, 2]).max() > 1.0
    np.testing.assert_allclose(swapped.positions(), _naive_positions(swapped), atol=1e-9)


@needs_mocap
def test_forward_kinematics_matches_a_naive_loop_on_real_frames(punch: bvh.Bvh) -> None:
    few = bvh.Bvh(punch.path, punch.joints, punch.frame_time, punch.motion[::150])
    np.testing.assert_allclose(few.positions(), _naive_positions(few), atol=1e-9)
    np.testing.assert_allclose(few.positions(), punch.positions()[::150], atol=1e-12)


def _line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        # Bad channel name.
        (
            lambda t: t.replace("Yrotation Xrotation Zrotation", "Yrotation Wrotation Zrotation"),
            r"^bad\.bvh: line 13: unknown channel 'Wrotation'",
        ),
        # A frame with too few numbers (frame 1, line 25).
        (
            lambda t: t.replace("0 0 0 0 0 0 0 0 0 0 0 0", "0 0 0 0 0 0 0 0 0 0 0"),
            r"^bad\.bvh: line 25: frame 1 has 11 numbers, expected 12",
        ),
        # Truncated in the frames.
        (
            lambda t: "\n".join(t.splitlines()[:25]) + "\n",
            r"^bad\.bvh: line 25: the file ends after 2 of 3 frames",
        ),
        # Truncated in the hierarchy.
        (
            lambda t: "\n".join(t.splitlines()[:12]),
            r"^bad\.bvh: line 12: expected .*reached the end of the file",
        ),
        # No MOTION (the hierarchy is complete).
        (lambda t: t.split("MOTION")[0], r"^bad\.bvh: line 20: no MOTION section"),
        (lambda t: t.replace("Frames: 3", "Frames: x"), r"line 22: Frames must be a positive"),
        (lambda t: t.replace("Frame Time:", "Frame Tim:"), r"line 23: expected 'Frame Time"),
        (lambda t: t.replace("-90.0", "abc"), r"line 24: frame 0: 'abc' is not a number"),
        (lambda t: t.replace("OFFSET 10.0 20.0", "OFFSET 10.0 x"), r"line 8: expected OFFSET y"),
        (lambda t: t.replace("CHANNELS 3 X", "CHANNELS three X"), r"line 9: expected the chan"),
        (lambda t: t.replace("JOINT lower", "JOINT upper"), r"line 10: joint 'upper' already"),
        (lambda t: t.replace("\tJOINT upper", "\tBONE upper"), r"line 6: expected JOINT, End S"),
        (lambda t: t.replace("Frames: 3", "Frames: 2"), r"line 26: more frame lines than Fra"),
        (lambda t: "", r"line 1: empty file"),
    ],
)
def test_malformed_files_name_the_line(edit, pattern: str) -> None:
    with pytest.raises(ClipError, match=pattern) as info:
        bvh.parse_bvh(edit(TINY), "bad.bvh")
    assert "\n" not in str(info.value)
    assert info.value.path == "bad.bvh"


def test_truncated_real_sized_file_and_unreadable_path(tmp_path: Path) -> None:
    text = TINY + "".join("0 " * 12 + "\n" for _ in range(5))
    cut = text.replace("Frames: 3", "Frames: 10")[:-30]  # mid-line in the last frame
    path = tmp_path / "cut.bvh"
    path.write_text(cut)
    with pytest.raises(ClipError, match=r"cut\.bvh: line 30: frame 6 has \d+ numbers"):
        bvh.read_bvh(path)
    with pytest.raises(ClipError, match="cannot read the BVH file"):
        bvh.read_bvh(tmp_path / "missing.bvh")
    assert _line_of(TINY, "Frames:") == 22


@needs_mocap
def test_truncated_cmu_file(tmp_path: Path) -> None:
    lines = _path("02_05").read_text().splitlines(keepends=True)
    path = tmp_path / "short.bvh"
    path.write_text("".join(lines[:1000]))
    with pytest.raises(ClipError, match=r"short\.bvh: line 1000: the file ends after 332 of 927"):
        bvh.read_bvh(path)
    path.write_text("".join(lines[:300]))
    with pytest.raises(ClipError, match=r"short\.bvh: line 300: expected .*end of the file"):
        bvh.read_bvh(path)


# --------------------------------------------------------------------------------------------
# The CLI and a tracking run on the real motion


@needs_mocap
def test_cli_renders_a_clip_from_the_punch(tmp_path: Path) -> None:
    from jcmm_viz.clip import load_clip

    args = [str(tmp_path), "--bvh", str(_path("02_05")), "--frames", "10", "--seed", "2"]
    result = CliRunner().invoke(synth_command, [*args, "--bvh-start", "1.5", "--noise", "1"])
    assert result.exit_code == 0, result.output
    video, sidecar = (Path(p) for p in result.output.split())
    clip = load_clip(video)
    assert clip.frame_count == 10
    data = json.loads(sidecar.read_text())
    assert data["synth"]["motion"] == "external" and data["synth"]["seed"] == 2
    expected = bvh.camera_arm(_path("02_05"), seed=2, start_s=1.5, frames=10)
    np.testing.assert_allclose(data["ground_truth"], expected, atol=1e-9)
    # Where the motion came from travels with the clip, and so with its recordings.
    import hashlib

    source = data["synth"]["bvh"]
    assert source["file"] == _path("02_05").name and source["start_s"] == 1.5
    assert source["sha256"] == hashlib.sha256(_path("02_05").read_bytes()).hexdigest()
    from jcmm_viz.cli.main import cli

    out = tmp_path / "run.rrd"
    assert CliRunner().invoke(cli, [str(video), "-n", "5", "-o", str(out)]).exit_code == 0
    shown = CliRunner().invoke(cli, ["inspect", str(out)]).output
    assert f"--bvh {_path('02_05').name} --bvh-start 1.5" in shown


@needs_mocap
def test_cli_renders_the_punch_with_its_own_body_motion(tmp_path: Path) -> None:
    from jcmm_viz.cli.main import cli

    args = [str(tmp_path), "--bvh", str(_path("02_05")), "--frames", "40", "--body", "mocap"]
    result = CliRunner().invoke(synth_command, args)
    assert result.exit_code == 0, result.output
    video, sidecar = (Path(p) for p in result.output.split())
    data = json.loads(sidecar.read_text())
    assert data["synth"]["body"] == {"motion": "mocap"}
    unpinned = bvh.camera_arm(_path("02_05"), seed=0, frames=40, pin_shoulder=False)
    np.testing.assert_allclose(data["ground_truth"], unpinned, atol=1e-9)
    shoulder = unpinned[:, 0]
    assert np.linalg.norm(shoulder - shoulder[0], axis=1).max() > 100.0  # the body moves
    out = tmp_path / "run.rrd"
    assert CliRunner().invoke(cli, [str(video), "-n", "5", "-o", str(out)]).exit_code == 0
    shown = CliRunner().invoke(cli, ["inspect", str(out)]).output
    assert f"--bvh {_path('02_05').name} --body mocap" in shown


@needs_mocap
@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--bvh-start", "-1"], "--bvh-start': must be a finite number of seconds >= 0"),
        (["--frames", "500"], "at most 386 frames"),
        (["--bvh-start", "30"], "past the motion's end"),
    ],
)
def test_cli_bvh_errors(tmp_path: Path, extra: list[str], message: str) -> None:
    result = CliRunner().invoke(
        synth_command, [str(tmp_path), "--bvh", str(_path("02_05")), *extra]
    )
    assert result.exit_code != 0 and message in result.output, result.output
    assert "Traceback" not in result.output


def test_cli_bvh_errors_without_mocap(tmp_path: Path) -> None:
    result = CliRunner().invoke(synth_command, [str(tmp_path), "--bvh-start", "1"])
    assert result.exit_code == 2 and "needs --bvh PATH" in result.output
    bad = tmp_path / "bad.bvh"
    bad.write_text(TINY.replace("Xrotation Zrotation", "Xrotation Qrotation"))
    result = CliRunner().invoke(synth_command, [str(tmp_path), "--bvh", str(bad)])
    assert result.exit_code == 2, result.output
    assert "bad.bvh: line 9: unknown channel 'Qrotation'" in result.output


# Measured at 10c1afb (robust, N=100, seed 0, the first 60 frames at 25 fps), docs/tracker.md
# "Real motion: the CMU punch": shoulder held (0 mm); elbow 292.9 mm mean 3D (max 503.7), 27.89
# px, lost 91.5%; wrist 254.1 mm (max 480.7), 24.27 px, lost 96.6%. Standing still at frame
# 0 would be 115.6 px off at the wrist, 30.5 px at the elbow. Along the camera's depth axis the
# mean absolute error is 259 mm (elbow) and 236 mm (wrist), across it 24-105 mm.
_PUNCH_DEPTH = (
    "one view cannot see depth, and the punch (CMU 02_05) goes across the body (the wrist "
    "374 mm towards the subject's left) and towards the camera (150-316 mm in front of the "
    "shoulder; the forearm's image shrinks from 65 to 1 px at frame 9, the upper arm's from 72 "
    "to 10 px at frame 30): measured (robust, N=100, seed 0, 60 frames) "
)


@pytest.fixture(scope="module")
def punch_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """One tracking run of the punch's first 60 frames (rendered), shared by the tests below:
    the summary, the per-frame pixel errors and the error of standing still at frame 0."""
    from jcmm_viz.clip import load_clip
    from jcmm_viz.config import preset
    from jcmm_viz.pipeline import run

    trajectory = bvh.camera_arm(_path("02_05"), seed=0, frames=60)
    folder = tmp_path_factory.mktemp("punch")
    video, _ = synth.write_clip(folder, trajectory=trajectory, seed=0, name="punch")
    clip = load_clip(video)
    result = run(clip, preset("robust", particles=100))
    uv = clip.camera.project(clip.ground_truth.reshape(-1, 3))[0].reshape(-1, 3, 2)
    return {
        "result": result,
        "summary": result.metrics.summary(),
        "pixels": np.array(result.metrics.pixel_errors),  # (59, 3), frames 1..59
        "still_px": np.linalg.norm(uv[1:] - uv[0], axis=2).mean(axis=0),  # (3,)
    }


@needs_mocap
@pytest.mark.slow
def test_track_the_real_punch(punch_run: dict, capsys: pytest.CaptureFixture[str]) -> None:
    """What the tracker does achieve on the real punch: it follows the wrist in the image.
    The 3D outcome, which it does not achieve, is the strict xfails below."""
    result, summary = punch_run["result"], punch_run["summary"]
    with capsys.disabled():
        print()
        for joint, m in summary.items():
            print(
                f"  CMU 02_05 punch, 60 frames, robust N=100: {joint:<15} mean 3D "
                f"{m.mean_3d:6.1f} mm  max {m.max_3d:6.1f} mm  {m.mean_px:6.2f} px  "
                f"lost {100 * m.lost_fraction:4.1f}%"
            )
    assert result.frames == 60 and result.interrupted is None
    assert set(summary) == {"right_shoulder", "right_elbow", "right_wrist"}
    assert all(m.frames == 59 for m in summary.values())  # the start frame is not counted
    for m in summary.values():
        assert math.isfinite(m.mean_3d) and math.isfinite(m.mean_px)
    # The shoulder is held at its frame-0 position (Eqn 13) and the clip pins it: exact (up
    # to rounding, 3e-14 mm measured).
    assert summary["right_shoulder"].max_3d < 1e-9
    # The wrist in the image: 24.3 px measured, against 115.6 px for standing still at frame
    # 0 (a ratio of 0.21); the paper preset, which loses it, is at 83.8 px.
    still = punch_run["still_px"]
    assert still[2] == pytest.approx(115.6, abs=0.1)  # the motion, not the tracker
    assert summary["right_wrist"].mean_px < 36.0
    assert summary["right_wrist"].mean_px < 0.35 * still[2]
    # The start, before the forearm points at the camera (frame 9): frames 1-6 measured at
    # 2-5 px (elbow) and 1-7 px (wrist).
    assert punch_run["pixels"][:6, 1].max() < 10.0
    assert punch_run["pixels"][:6, 2].max() < 15.0


@needs_mocap
@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason=_PUNCH_DEPTH + "the wrist is lost (3D error over 100 mm) on 96.6% of the frames, "
    "254.1 mm mean 3D error, 236 mm of it along the camera's depth axis, while it is only "
    "24.3 px off in the image",
)
def test_track_the_real_punch_keeps_the_wrist(punch_run: dict) -> None:
    assert punch_run["summary"]["right_wrist"].lost_fraction < 0.10


@needs_mocap
@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason=_PUNCH_DEPTH + "the elbow is lost on 91.5% of the frames, 292.9 mm mean 3D error, "
    "259 mm of it along the camera's depth axis; its image error (27.9 px) is barely under "
    "that of standing still (30.5 px)",
)
def test_track_the_real_punch_keeps_the_elbow(punch_run: dict) -> None:
    assert punch_run["summary"]["right_elbow"].lost_fraction < 0.10
