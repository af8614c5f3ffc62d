"""Biovision BVH motion capture: a parser, vectorised forward kinematics, and the right arm.

The data used in this project was obtained from mocap.cs.cmu.edu. The database was created
with funding from NSF EIA-0196217.

The two fixture files (CMU subjects 02_05 "punch / strike" and 02_06 "lift arm", retargeted
onto Reallusion's ``CC_Base_*`` rig; see ``shared/data/mocap/README.md``) are read from
:func:`mocap_dir` and never copied into the project. They are CMU data, not HumanEva data.

Parsing (:func:`read_bvh`, :func:`parse_bvh`) follows the usual BVH grammar: ``HIERARCHY``
with ``ROOT``/``JOINT``/``End Site`` blocks, each with an ``OFFSET`` and (joints) ``CHANNELS``
in any order, then ``MOTION`` with ``Frames:``, ``Frame Time:`` and one line of numbers per
frame. Every problem is a :class:`~jcmm_viz.errors.ClipError` ``"<file>: line N: ..."``.

Forward kinematics (:meth:`Bvh.positions`) is vectorised over frames (one loop over joints):
a joint's local rotation is the product of its rotation channels' matrices *in channel order*
(``CHANNELS 3 Zrotation Yrotation Xrotation`` gives ``Rz @ Ry @ Rx``), angles in degrees;
its local translation is ``OFFSET`` plus its position channels. A joint's world position is
``parent_position + parent_rotation @ (offset + translation)`` and its world rotation is
``parent_rotation @ local_rotation``. Positions are in the file's units and axes.

The right arm (:func:`load_arm`) is ``CC_Base_R_Upperarm`` (shoulder), ``CC_Base_R_Forearm``
(elbow) and ``CC_Base_R_Hand`` (wrist), converted from centimetres with Y up to the project's
millimetres with Z up: ``(x, y, z) -> (10 x, -10 z, 10 y)`` (a proper rotation, +90 degrees
about X), and resampled from the file's 60 fps by linear interpolation over time.

Pinned shoulder: the trackers hold the shoulder (the chain's root) at its frame-0 position,
but a real subject's shoulder moves with the whole body (steps, torso lean). With
``pin_shoulder=True`` (the default) the shoulder's own displacement from frame 0 is subtracted
from all three joints, so the shoulder stays put and the elbow and wrist keep their real motion
*relative to the shoulder* (translation removed; the torso's rotation stays in the arm's
motion). With ``pin_shoulder=False`` the joints are the mocap's world positions.

:func:`arm_for_camera` then places that arm in the synthetic scene of :mod:`jcmm_viz.scene`
(the subject's right shoulder at :data:`jcmm_viz.scene.SHOULDER`, facing -y, right at -x),
using the facing measured by :func:`subject_facing`, and checks that the elbow and wrist stay
in front of the camera and inside its image. :func:`camera_arm` does all of it for one file.
"""

from __future__ import annotations

import functools
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jcmm_viz.errors import ClipError
from jcmm_viz.scene import SHOULDER, synth_camera

__all__ = [
    "ARM_JOINTS",
    "LEFT_SHOULDER",
    "CM_TO_MM_Z_UP",
    "MOCAP_FILES",
    "Bvh",
    "BvhJoint",
    "mocap_dir",
    "read_bvh",
    "parse_bvh",
    "to_mm_z_up",
    "resample",
    "load_arm",
    "subject_facing",
    "arm_for_camera",
    "check_in_view",
    "camera_arm",
]

#: The right-arm chain of the CC_Base rig: shoulder, elbow, wrist (order of jcmm_viz.synth.JOINTS).
ARM_JOINTS = ("CC_Base_R_Upperarm", "CC_Base_R_Forearm", "CC_Base_R_Hand")
#: The left shoulder, with the right one the subject's left-right axis (for the facing).
LEFT_SHOULDER = "CC_Base_L_Upperarm"
#: File units (cm, Y up) -> project units (mm, Z up): ``p_mm = CM_TO_MM_Z_UP @ p_cm``.
CM_TO_MM_Z_UP = 10.0 * np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
CM_TO_MM_Z_UP.setflags(write=False)
#: The fixture files in :func:`mocap_dir`, by short name.
MOCAP_FILES = {
    "02_05": "cmu_02_05_punch_strike.bvh",
    "02_06": "cmu_02_06_lift_arm.bvh",
}

_POSITION = ("Xposition", "Yposition", "Zposition")
_ROTATION = ("Xrotation", "Yrotation", "Zrotation")
_CHANNELS = {name.lower(): name for name in _POSITION + _ROTATION}
#: A point of the arm this close to the camera (mm, along the optical axis) counts as behind it.
_MIN_DEPTH_MM = 500.0


def mocap_dir() -> Path:
    """The folder of the CMU BVH fixtures: ``$JCMM_MOCAP_DIR``, else ``../shared/data/mocap``
    beside the repository root. It may not exist (tests then skip)."""
    env = os.environ.get("JCMM_MOCAP_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mocap"


# --------------------------------------------------------------------------------------------
# Parsing


@dataclass(frozen=True, eq=False)
class BvhJoint:
    """One ``ROOT``/``JOINT``: its parent's index (None for a root), ``OFFSET`` (3,), channel
    names in file order, the index of its first channel in a frame's numbers, and the
    ``End Site`` offset if it has one."""

    name: str
    parent: int | None
    offset: np.ndarray
    channels: tuple[str, ...]
    first_channel: int
    end_site: np.ndarray | None = None
    line: int = 0


@dataclass(frozen=True, eq=False)
class Bvh:
    """A parsed BVH file: joints in file order (parents before children), the frame time in
    seconds and the channel values ``motion`` ``(frames, channels)``."""

    path: Path
    joints: tuple[BvhJoint, ...]
    frame_time: float
    motion: np.ndarray

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def channel_count(self) -> int:
        return sum(len(j.channels) for j in self.joints)

    @property
    def frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last."""
        return (self.frames - 1) * self.frame_time

    def index(self, name: str) -> int:
        for i, joint in enumerate(self.joints):
            if joint.name == name:
                return i
        raise ClipError(self.path, f"no joint named {name!r}")

    def chain(self, name: str) -> tuple[str, ...]:
        """Joint names from the root down to ``name``."""
        out = []
        i: int | None = self.index(name)
        while i is not None:
            out.append(self.joints[i].name)
            i = self.joints[i].parent
        return tuple(reversed(out))

    def global_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations ``(F, J, 3, 3)`` and positions ``(F, J, 3)`` of every joint
        (computed once, then cached; read-only)."""
        return self._transforms

    @functools.cached_property
    def _transforms(self) -> tuple[np.ndarray, np.ndarray]:
        f = self.frames
        n = len(self.joints)
        rot = np.empty((f, n, 3, 3))
        pos = np.empty((f, n, 3))
        for i, joint in enumerate(self.joints):
            local_r, local_t = _local_transform(joint, self.motion)
            if joint.parent is None:
                rot[:, i] = local_r
                pos[:, i] = local_t
            else:
                p = joint.parent
                rot[:, i] = rot[:, p] @ local_r
                pos[:, i] = pos[:, p] + np.einsum("fij,fj->fi", rot[:, p], local_t)
        rot.setflags(write=False)
        pos.setflags(write=False)
        return rot, pos

    def positions(self, names: tuple[str, ...] | list[str] | None = None) -> np.ndarray:
        """World positions ``(F, J, 3)`` (file units and axes) of ``names`` (default: all)."""
        _, pos = self.global_transforms()
        if names is None:
            return pos
        return pos[:, [self.index(name) for name in names]]


def _axis_rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    """``(F,)`` angles -> ``(F, 3, 3)`` right-handed rotations about ``axis`` ('X', 'Y', 'Z')."""
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    if axis == "X":
        rows = ((one, zero, zero), (zero, c, -s), (zero, s, c))
    elif axis == "Y":
        rows = ((c, zero, s), (zero, one, zero), (-s, zero, c))
    else:
        rows = ((c, -s, zero), (s, c, zero), (zero, zero, one))
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def _local_transform(joint: BvhJoint, motion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations ``(F, 3, 3)`` (channel order) and translations ``(F, 3)``."""
    f = motion.shape[0]
    rot = np.broadcast_to(np.eye(3), (f, 3, 3)).copy()
    trans = np.broadcast_to(joint.offset, (f, 3)).copy()
    for k, channel in enumerate(joint.channels):
        values = motion[:, joint.first_channel + k]
        axis = channel[0]
        if channel.endswith("position"):
            trans[:, "XYZ".index(axis)] += values
        else:
            rot = rot @ _axis_rotation(axis, values)
    return rot, trans


class _Tokens:
    """Whitespace-separated tokens of the hierarchy, each with its 1-based line number."""

    def __init__(self, path: Path, lines: list[str]) -> None:
        self.path = path
        self.items: list[tuple[str, int]] = []
        self.pos = 0
        self.last_line = len(lines)
        self.motion_line: int | None = None
        for number, line in enumerate(lines, start=1):
            words = line.split()
            if words and words[0] == "MOTION":
                self.motion_line = number
                break
            self.items.extend((w, number) for w in words)

    def fail(self, line: int, message: str) -> ClipError:
        return ClipError(self.path, f"line {line}: {message}")

    def peek(self) -> tuple[str, int] | None:
        return self.items[self.pos] if self.pos < len(self.items) else None

    def next(self, what: str) -> tuple[str, int]:
        item = self.peek()
        if item is None:
            line = self.motion_line if self.motion_line is not None else self.last_line
            where = "MOTION" if self.motion_line is not None else "the end of the file"
            raise self.fail(line, f"expected {what}, reached {where} (truncated hierarchy?)")
        self.pos += 1
        return item

    def expect(self, word: str) -> int:
        token, line = self.next(repr(word))
        if token != word:
            raise self.fail(line, f"expected {word!r}, got {token!r}")
        return line

    def number(self, what: str) -> float:
        token, line = self.next(what)
        try:
            value = float(token)
        except ValueError:
            raise self.fail(line, f"expected {what} (a number), got {token!r}") from None
        if not math.isfinite(value):
            raise self.fail(line, f"{what} must be finite, got {token!r}")
        return value


def _parse_offset(tokens: _Tokens) -> np.ndarray:
    tokens.expect("OFFSET")
    return np.array([tokens.number(f"OFFSET {axis}") for axis in "xyz"])


def _parse_channels(tokens: _Tokens) -> tuple[str, ...]:
    tokens.expect("CHANNELS")
    count_token, count_line = tokens.next("the channel count")
    if not count_token.isdigit():
        raise tokens.fail(count_line, f"expected the channel count, got {count_token!r}")
    count = int(count_token)
    if count > 6:
        raise tokens.fail(count_line, f"a joint has at most 6 channels, got {count}")
    names = []
    for _ in range(count):
        token, token_line = tokens.next("a channel name")
        name = _CHANNELS.get(token.lower())
        if name is None:
            raise tokens.fail(
                token_line,
                f"unknown channel {token!r}; expected one of {', '.join(_POSITION + _ROTATION)}",
            )
        if name in names:
            raise tokens.fail(token_line, f"channel {name} listed twice")
        names.append(name)
    return tuple(names)


def _parse_hierarchy(tokens: _Tokens) -> list[BvhJoint]:
    tokens.expect("HIERARCHY")
    joints: list[BvhJoint] = []
    seen: dict[str, int] = {}
    channel = 0

    def parse_joint(parent: int | None, keyword_line: int) -> None:
        nonlocal channel
        name, name_line = tokens.next("a joint name")
        if name in ("{", "}"):
            raise tokens.fail(name_line, f"expected a joint name, got {name!r}")
        if name in seen:
            raise tokens.fail(name_line, f"joint {name!r} already defined on line {seen[name]}")
        seen[name] = name_line
        tokens.expect("{")
        offset = _parse_offset(tokens)
        channels = _parse_channels(tokens)
        index = len(joints)
        joints.append(BvhJoint(name, parent, offset, channels, channel, None, keyword_line))
        channel += len(channels)
        end_site = None
        while True:
            token, line = tokens.next("JOINT, End Site or '}'")
            if token == "}":
                break
            if token == "JOINT":
                parse_joint(index, line)
            elif token == "End":
                tokens.expect("Site")
                if end_site is not None:
                    raise tokens.fail(line, f"joint {name!r} has a second End Site")
                tokens.expect("{")
                end_site = _parse_offset(tokens)
                tokens.expect("}")
            else:
                raise tokens.fail(line, f"expected JOINT, End Site or '}}', got {token!r}")
        if end_site is not None:
            j = joints[index]
            joints[index] = BvhJoint(
                j.name, j.parent, j.offset, j.channels, j.first_channel, end_site, j.line
            )

    while tokens.peek() is not None:
        token, line = tokens.next("ROOT")
        if token != "ROOT":
            raise tokens.fail(line, f"expected ROOT or MOTION, got {token!r}")
        parse_joint(None, line)
    if not joints:
        line = tokens.motion_line or tokens.last_line
        raise tokens.fail(line, "the hierarchy has no ROOT")
    return joints


_FRAMES = re.compile(r"^\s*Frames:\s*(\S+)\s*$")
_FRAME_TIME = re.compile(r"^\s*Frame\s+Time:\s*(\S+)\s*$")


def parse_bvh(text: str, path: str | os.PathLike = "<bvh>") -> Bvh:
    """Parse BVH ``text``; ``path`` names the file in error messages."""
    path = Path(path)
    lines = text.splitlines()
    tokens = _Tokens(path, lines)
    if not tokens.items:
        raise ClipError(path, "line 1: empty file, expected HIERARCHY")
    joints = _parse_hierarchy(tokens)
    if tokens.motion_line is None:
        raise ClipError(path, f"line {len(lines)}: no MOTION section (truncated file?)")
    channels = sum(len(j.channels) for j in joints)

    def fail(line: int, message: str) -> ClipError:
        return ClipError(path, f"line {line}: {message}")

    number = tokens.motion_line  # 1-based line of MOTION; lines[number] is the next one
    if tokens.motion_line is not None and lines[number - 1].split() != ["MOTION"]:
        raise fail(number, "expected MOTION alone on its line")

    def header(pattern: re.Pattern, what: str, index: int) -> str:
        if index >= len(lines):
            raise fail(len(lines), f"expected {what!r} after MOTION, reached the end of the file")
        match = pattern.match(lines[index])
        if match is None:
            raise fail(index + 1, f"expected {what!r}, got {lines[index].strip()[:40]!r}")
        return match.group(1)

    frames_token = header(_FRAMES, "Frames: N", number)
    if not frames_token.isdigit() or int(frames_token) < 1:
        raise fail(number + 1, f"Frames must be a positive integer, got {frames_token!r}")
    frames = int(frames_token)
    time_token = header(_FRAME_TIME, "Frame Time: seconds", number + 1)
    try:
        frame_time = float(time_token)
    except ValueError:
        frame_time = float("nan")
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise fail(number + 2, f"Frame Time must be a positive number, got {time_token!r}")
    first = number + 2  # index into lines of frame 0
    rows = [line.split() for line in lines[first:]]
    while rows and not rows[-1]:  # trailing blank lines
        rows.pop()
    for k, row in enumerate(rows):
        if len(row) != channels:
            if k >= frames:
                raise fail(first + k + 1, f"more frame lines than Frames: {frames}")
            raise fail(
                first + k + 1,
                f"frame {k} has {len(row)} numbers, expected {channels} (one per channel)",
            )
    if len(rows) != frames:
        if len(rows) < frames:
            raise fail(
                max(first + len(rows), 1),
                f"the file ends after {len(rows)} of {frames} frames (truncated?)",
            )
        raise fail(first + frames + 1, f"more frame lines than Frames: {frames}")
    try:
        motion = np.array(rows, dtype=np.float64).reshape(frames, channels)
    except ValueError:
        for k, row in enumerate(rows):
            for value in row:
                try:
                    float(value)
                except ValueError:
                    raise fail(first + k + 1, f"frame {k}: {value!r} is not a number") from None
        raise  # pragma: no cover - one of the values failed above
    bad = ~np.isfinite(motion)
    if bad.any():
        k = int(np.argwhere(bad)[0, 0])
        raise fail(first + k + 1, f"frame {k} has a non-finite value")
    motion.setflags(write=False)
    return Bvh(path, tuple(joints), frame_time, motion)


def read_bvh(path: str | os.PathLike) -> Bvh:
    """Read and parse a BVH file (:class:`ClipError` if it is missing or malformed)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ClipError(path, f"cannot read the BVH file: {exc.strerror or exc}") from None
    return parse_bvh(text, path)


# --------------------------------------------------------------------------------------------
# The right arm


def to_mm_z_up(points_cm: np.ndarray) -> np.ndarray:
    """``(..., 3)`` centimetres, Y up -> millimetres, Z up: ``(x, y, z) -> (10x, -10z, 10y)``."""
    return np.asarray(points_cm, dtype=np.float64) @ CM_TO_MM_Z_UP.T


def resample(
    chain: np.ndarray, src_fps: float, fps: float, start_s: float = 0.0, frames: int | None = None
) -> np.ndarray:
    """Resample a ``(F, J, 3)`` joint chain (joint ``j``'s parent is ``j - 1``) by linear
    interpolation over time: frame ``k`` is at ``start_s + k / fps`` seconds.

    The root is interpolated linearly; each bone vector is interpolated linearly and then
    rescaled to the linearly interpolated length, so a rigid bone keeps its length exactly
    (a plain position lerp shortens the chord, by up to ~0.3 mm here at peak speed).
    ``frames=None`` takes every frame that fits in the source.
    """
    chain = np.asarray(chain, dtype=np.float64)
    n = chain.shape[0]
    duration = (n - 1) / src_fps
    if frames is None:
        frames = int(math.floor((duration - start_s) * fps + 1e-9)) + 1
    t = start_s + np.arange(frames) / fps
    x = t * src_fps
    i0 = np.clip(np.floor(x).astype(np.int64), 0, max(n - 2, 0))
    i1 = np.minimum(i0 + 1, n - 1)
    w = np.clip(x - i0, 0.0, 1.0)[:, None]

    def lerp(a: np.ndarray) -> np.ndarray:
        return a[i0] * (1.0 - w) + a[i1] * w

    out = np.empty((frames, chain.shape[1], 3))
    out[:, 0] = lerp(chain[:, 0])
    bones = np.diff(chain, axis=1)  # (F, J-1, 3)
    lengths = np.linalg.norm(bones, axis=2)
    for j in range(bones.shape[1]):
        v = lerp(bones[:, j])
        norm = np.linalg.norm(v, axis=1, keepdims=True)
        v = v / np.where(norm > 0, norm, 1.0) * lerp(lengths[:, j][:, None])
        out[:, j + 1] = out[:, j] + v
    return out


def _window(bvh: Bvh, fps: float, start_s: float, frames: int | None) -> tuple[float, int]:
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    if not (isinstance(start_s, (int, float)) and math.isfinite(start_s) and start_s >= 0):
        raise ValueError(f"start_s must be a number >= 0, got {start_s!r}")
    if start_s > bvh.duration:
        raise ClipError(
            bvh.path, f"start {start_s:g} s is past the motion's end ({bvh.duration:.3f} s)"
        )
    available = int(math.floor((bvh.duration - start_s) * fps + 1e-9)) + 1
    if frames is None:
        return float(start_s), available
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
        raise ValueError(f"frames must be a positive integer, got {frames!r}")
    if frames > available:
        raise ClipError(
            bvh.path,
            f"{frames} frames at {fps:g} fps from {start_s:g} s need "
            f"{start_s + (frames - 1) / fps:.3f} s; the motion ends at {bvh.duration:.3f} s "
            f"(at most {available} frames)",
        )
    return float(start_s), int(frames)


def _as_bvh(source: Bvh | str | os.PathLike) -> Bvh:
    return source if isinstance(source, Bvh) else read_bvh(source)


def load_arm(
    path: Bvh | str | os.PathLike,
    *,
    fps: float = 25.0,
    start_s: float = 0.0,
    frames: int | None = None,
    pin_shoulder: bool = True,
) -> np.ndarray:
    """The right shoulder, elbow and wrist ``(frames, 3, 3)`` in mm, Z up, at ``fps``.

    Frame ``k`` is the motion at ``start_s + k / fps`` seconds, linearly interpolated from the
    file's frames (:func:`resample`); ``frames=None`` takes all that fit. With ``pin_shoulder``
    (the default) the shoulder's displacement from frame 0 is subtracted from every joint (see
    the module docstring). ``path`` may also be a parsed :class:`Bvh`.
    """
    bvh = _as_bvh(path)
    start_s, frames = _window(bvh, fps, start_s, frames)
    chain = to_mm_z_up(bvh.positions(ARM_JOINTS))
    arm = resample(chain, bvh.fps, fps, start_s, frames)
    if pin_shoulder:
        arm = arm - (arm[:, :1] - arm[:1, :1])
    return arm


def subject_facing(path: Bvh | str | os.PathLike, *, time_s: float = 0.0) -> np.ndarray:
    """The subject's horizontal facing at ``time_s`` (unit ``(3,)``, mm Z-up world, z = 0).

    From the left-right shoulder axis (``CC_Base_R_Upperarm`` -> ``CC_Base_L_Upperarm``): the
    subject faces ``up x (right - left)``, perpendicular to that axis, so its right is
    ``facing x up``.
    """
    bvh = _as_bvh(path)
    start_s, _ = _window(bvh, 25.0, time_s, 1)
    pts = to_mm_z_up(bvh.positions((ARM_JOINTS[0], LEFT_SHOULDER)))
    pts = resample(pts, bvh.fps, 25.0, start_s, 1)[0]
    right_axis = pts[0] - pts[1]
    facing = np.cross([0.0, 0.0, 1.0], right_axis)
    facing[2] = 0.0
    norm = float(np.linalg.norm(facing))
    if norm < 1e-6:
        raise ClipError(bvh.path, f"cannot tell the subject's facing at {time_s:g} s")
    return facing / norm


def arm_for_camera(
    traj: np.ndarray,
    facing: np.ndarray,
    *,
    camera=None,
    source: str | os.PathLike = "trajectory",
    fps: float = 25.0,
) -> np.ndarray:
    """Re-express a ``(F, 3, 3)`` right arm in the synthetic subject's frame.

    Rotates about the vertical through the frame-0 shoulder so that ``facing`` (the mocap
    subject's horizontal forward direction, e.g. from :func:`subject_facing`) becomes -y (the
    subject's right then ends at -x), and translates so the frame-0 shoulder is
    :data:`jcmm_viz.scene.SHOULDER`. With ``camera``, also :func:`check_in_view` (errors name
    ``source`` and give times at ``fps``).
    """
    traj = np.asarray(traj, dtype=np.float64)
    if traj.ndim != 3 or traj.shape[1:] != (3, 3) or traj.shape[0] < 1:
        raise ValueError(f"trajectory must have shape (frames, 3, 3), got {traj.shape}")
    facing = np.asarray(facing, dtype=np.float64).reshape(-1)
    if facing.shape != (3,) or math.hypot(facing[0], facing[1]) < 1e-9:
        raise ValueError(f"facing must be a horizontal (3,) direction, got {facing!r}")
    angle = -math.pi / 2 - math.atan2(facing[1], facing[0])
    c, s = math.cos(angle), math.sin(angle)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out = (traj - traj[0, 0]) @ rz.T + SHOULDER
    if camera is not None:
        check_in_view(out, camera, source=source, fps=fps)
    return out


def check_in_view(
    traj: np.ndarray, camera, *, source: str | os.PathLike = "trajectory", fps: float = 25.0
) -> None:
    """Raise :class:`ClipError` (naming ``source``) unless the elbow and wrist of every frame
    are at least 0.5 m in front of ``camera`` and project inside its image."""
    traj = np.asarray(traj, dtype=np.float64)
    depth = camera.world_to_camera(traj[:, 1:])[..., 2]
    uv, _ = camera.project(traj[:, 1:])
    inside = camera.in_image(uv)
    for j, name in ((0, "elbow"), (1, "wrist")):
        behind = np.flatnonzero(depth[:, j] < _MIN_DEPTH_MM)
        if behind.size:
            k = int(behind[0])
            raise ClipError(
                source,
                f"frame {k} ({k / fps:.2f} s): the {name} is {depth[k, j]:.0f} mm from the "
                f"camera plane, not in front of it",
            )
    for j, name in ((0, "elbow"), (1, "wrist")):
        out = np.flatnonzero(~inside[:, j])
        if out.size:
            k = int(out[0])
            u, v = uv[k, j]
            raise ClipError(
                source,
                f"frame {k} ({k / fps:.2f} s): the {name} projects to ({u:.0f}, {v:.0f}) px, "
                f"outside the {camera.width}x{camera.height} image",
            )


def camera_arm(
    path: Bvh | str | os.PathLike,
    *,
    seed: int = 0,
    fps: float = 25.0,
    start_s: float = 0.0,
    frames: int | None = None,
    pin_shoulder: bool = True,
) -> np.ndarray:
    """:func:`load_arm` placed for :func:`jcmm_viz.scene.synth_camera` ``(seed)`` by
    :func:`arm_for_camera` (facing measured at ``start_s``) and checked to stay in view."""
    bvh = _as_bvh(path)
    arm = load_arm(bvh, fps=fps, start_s=start_s, frames=frames, pin_shoulder=pin_shoulder)
    facing = subject_facing(bvh, time_s=start_s)
    return arm_for_camera(arm, facing, camera=synth_camera(seed), source=bvh.path, fps=fps)
