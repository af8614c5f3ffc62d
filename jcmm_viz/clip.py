"""The clip bundle reader: a video OpenCV can decode plus a ``jcmm-clip/1`` JSON sidecar.

The sidecar carries the calibrated camera, the joint tree and the ground truth (at least a
complete frame 0, which initialises the tracker). See docs/clip-format.md for the format.

Every problem with the input is raised as :class:`~jcmm_viz.errors.ClipError`, whose message
is one line ``"<file>: <what is wrong>"`` naming the sidecar or the video and, for sidecar
problems, the JSON location (``camera.K``, ``ground_truth[0][2]``, ...).

The reader owns the file: finding and decoding it, JSON types and the shapes the format
defines, the ground truth, and the video. What makes a camera or a joint tree valid is
:class:`~jcmm_viz.camera.Camera`'s and :class:`~jcmm_viz.skeleton.Skeleton`'s to say; the
reader reports their ValueError at the JSON location.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import operator
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from jcmm_viz.camera import MIN_DEPTH_MM, Camera
from jcmm_viz.errors import ClipError
from jcmm_viz.readahead import ReadAhead
from jcmm_viz.skeleton import MIN_BONE_MM, Skeleton

__all__ = [
    "SCHEMA",
    "MIN_BONE_MM",
    "VIDEO_SUFFIXES",
    "Clip",
    "Sidecar",
    "load_clip",
    "read_sidecar",
    "parse_sidecar",
    "parse_frame_range",
    "split_frame_range",
    "bound_frame_range",
]

#: The only sidecar schema this reader understands.
SCHEMA = "jcmm-clip/1"

#: Suffixes tried, in this order, for ``<stem>.<suffix>`` beside a sidecar without "video".
VIDEO_SUFFIXES = (".avi", ".mp4", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv")

_REQUIRED_KEYS = ("schema", "fps", "units", "camera", "joints", "parents", "ground_truth")
_REQUIRED_CAMERA_KEYS = ("image_size", "K", "R", "t")
_BLOCK = 1 << 20  # sha256 read size: 1 MiB


# --------------------------------------------------------------------------------------------
# Message helpers


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _fail(path: Path | str, message: str) -> ClipError:
    return ClipError(path, _one_line(message))


def _short(text: str, limit: int = 60) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _describe(value: Any) -> str:
    """A short, JSON-flavoured description of a value, for "got ..." in messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return f"the number {_json_number(value)}"
    if isinstance(value, str):
        return f"the string {_short(json.dumps(value))}"
    if isinstance(value, list):
        ragged = " ragged" if _list_shape(value) is None else ""
        return f"the{ragged} array {_short(_dump(value))}"
    if isinstance(value, dict):
        return "an object"
    return type(value).__name__


def _dump(value: Any) -> str:
    try:
        return json.dumps(value, separators=(", ", ": "))
    except (TypeError, ValueError):
        return repr(value)


def _json_number(value: float | int) -> str:
    if isinstance(value, float):
        if math.isnan(value):
            return "NaN"
        if math.isinf(value):
            return "Infinity" if value > 0 else "-Infinity"
        return repr(value)
    return _short(str(value), 30)


def _list_shape(value: Any) -> tuple[int, ...] | None:
    """Shape of a nested list (``()`` for a non-list), or None when it is ragged."""
    if not isinstance(value, list):
        return ()
    shapes = {_list_shape(v) for v in value}
    if len(shapes) > 1 or None in shapes:
        return None
    return (len(value),) + (shapes.pop() if shapes else ())


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


# --------------------------------------------------------------------------------------------
# Sidecar validation


@dataclass(frozen=True, eq=False)
class Sidecar:
    """The validated content of a sidecar (what :func:`parse_sidecar` returns).

    ``video`` is the sidecar's "video" value as written (None when absent);
    ``ground_truth`` is ``(F_gt, K, 3)`` float64 with NaN where unknown, ``F_gt >= 1``.
    """

    video: str | None
    fps: float
    units: str
    camera: Camera
    skeleton: Skeleton
    ground_truth: np.ndarray


class _Validator:
    """Checks one decoded sidecar; every failure is a ClipError naming the JSON location."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, message: str) -> ClipError:
        return _fail(self.path, message)

    def require(self, obj: dict, key: str, location: str = "") -> Any:
        if key not in obj:
            where = f"{location} has no key {key!r}" if location else f"missing key {key!r}"
            close = difflib.get_close_matches(key, [str(k) for k in obj], n=1, cutoff=0.75)
            hint = f" (found {close[0]!r}: a typo?)" if close else ""
            raise self.fail(f"{where}{hint}")
        return obj[key]

    def number(self, value: Any, location: str) -> float:
        if not _is_number(value):
            raise self.fail(f"{location} must be a number, got {_describe(value)}")
        try:
            result = float(value)
        except OverflowError:
            raise self.fail(f"{location} is too large a number: {_json_number(value)}") from None
        if not math.isfinite(result):
            raise self.fail(f"{location} is {_json_number(result)}; every number must be finite")
        return result

    def array(self, value: Any, shape: tuple[int, ...], location: str, what: str) -> np.ndarray:
        """A nested list of finite numbers of exactly ``shape`` -> float64 array."""
        actual = _list_shape(value)
        if actual != shape:
            got = _describe(value) if not actual else f"shape {actual}"
            raise self.fail(f"{location} must be {what}, got {got}")
        out = np.empty(shape, dtype=np.float64)
        for index in np.ndindex(*shape):
            item = value
            for i in index:
                item = item[i]
            out[index] = self.number(item, location + "".join(f"[{i}]" for i in index))
        return out

    # -- the pieces ---------------------------------------------------------------------------

    def top_level(self, data: Any) -> dict:
        if not isinstance(data, dict):
            raise self.fail(f"the top level must be a JSON object, got {_describe(data)}")
        schema = self.require(data, "schema")
        if schema != SCHEMA:
            shown = _short(json.dumps(schema)) if isinstance(schema, str) else _describe(schema)
            raise self.fail(f"schema is {shown}, but this reader understands only {SCHEMA!r}")
        for key in _REQUIRED_KEYS:
            self.require(data, key)
        return data

    def video(self, data: dict) -> str | None:
        video = data.get("video")
        if video is None:
            return None
        if not isinstance(video, str) or not video.strip():
            raise self.fail(
                f"video must be a file name (relative to the sidecar's folder), "
                f"got {_describe(video)}"
            )
        return video

    def units(self, value: Any) -> str:
        if value != "mm":
            shown = _short(json.dumps(value)) if isinstance(value, str) else _describe(value)
            raise self.fail(
                f'units is {shown}, but only "mm" is supported: write every position '
                f"and t in millimetres"
            )
        return value

    def fps(self, value: Any) -> float:
        fps = self.number(value, "fps")
        if fps <= 0:
            raise self.fail(f"fps must be > 0, got {_json_number(value)}")
        return fps

    # The camera and the joint tree check their own rules; the reader turns the JSON into
    # their parameters (numbers, the shapes the format defines) and their ValueError into
    # a ClipError at the JSON location.

    def image_size(self, value: Any) -> list[float]:
        location = "camera.image_size"
        if _list_shape(value) != (2,):
            raise self.fail(
                f"{location} must be [width, height], two positive integers (pixels), "
                f"got {_describe(value)}"
            )
        return [self.number(item, f"{location}[{i}]") for i, item in enumerate(value)]

    def distortion(self, value: Any) -> np.ndarray:
        if value is None:
            return np.zeros(5)
        shape = _list_shape(value)
        if shape is None or len(shape) != 1 or shape[0] < 4:
            got = f"shape {shape}" if shape else _describe(value)
            raise self.fail(
                f"camera.dist must be an array of 5 numbers [k1, k2, p1, p2, k3] (or 4, "
                f"k3 = 0), got {got}"
            )
        return self.array(value, shape, "camera.dist", "an array of numbers")

    def camera(self, value: Any) -> Camera:
        if not isinstance(value, dict):
            raise self.fail(f"camera must be an object, got {_describe(value)}")
        for key in _REQUIRED_CAMERA_KEYS:
            self.require(value, key, "camera")
        image_size = self.image_size(value["image_size"])
        K = self.array(value["K"], (3, 3), "camera.K", "a 3x3 array of numbers")
        R = self.array(value["R"], (3, 3), "camera.R", "a 3x3 rotation matrix (world -> camera)")
        t = self.array(value["t"], (3,), "camera.t", "an array of 3 numbers [tx, ty, tz] (mm)")
        dist = self.distortion(value.get("dist"))
        try:
            return Camera.from_calibration(K=K, R=R, t=t, image_size=image_size, dist=dist)
        except ValueError as exc:
            raise self.fail(f"camera.{exc}") from None

    def skeleton(self, joints: Any, parents: Any) -> Skeleton:
        if not isinstance(joints, list):
            raise self.fail(
                f"joints must be a non-empty array of joint names, got {_describe(joints)}"
            )
        if not isinstance(parents, list):
            raise self.fail(
                f"parents must be an array (one parent name or null per joint), "
                f"got {_describe(parents)}"
            )
        try:
            return Skeleton.from_names(joints, parents)
        except ValueError as exc:
            raise self.fail(str(exc)) from None

    def ground_truth(self, value: Any, skeleton: Skeleton) -> np.ndarray:
        joints = skeleton.joints
        k = len(joints)
        if not isinstance(value, list):
            raise self.fail(
                f"ground_truth must be an array with one entry per video frame, "
                f"got {_describe(value)}"
            )
        if not value:
            raise self.fail("ground_truth is empty, but frame 0 must be complete")
        gt = np.full((len(value), k, 3), np.nan)
        for f, entry in enumerate(value):
            location = f"ground_truth[{f}]"
            if entry is None:
                if f == 0:
                    raise self.fail(
                        f"{location} is null, but frame 0 must be complete (every joint known)"
                    )
                continue
            if not isinstance(entry, list) or len(entry) != k:
                got = f"{len(entry)} entries" if isinstance(entry, list) else _describe(entry)
                raise self.fail(
                    f"{location} must be an array of {k} joint positions ([x, y, z] or null, "
                    f"in joints order) or null, got {got}"
                )
            for j, point in enumerate(entry):
                where = f"{location}[{j}]"
                if point is None:
                    if f == 0:
                        raise self.fail(
                            f"{where} ({joints[j]}) is null, but frame 0 must be complete"
                        )
                    continue
                if _list_shape(point) != (3,):
                    raise self.fail(
                        f"{where} ({joints[j]}) must be [x, y, z] in mm or null, "
                        f"got {_describe(point)}"
                    )
                for axis, number in enumerate(point):
                    gt[f, j, axis] = self.number(number, f"{where}[{axis}] ({joints[j]})")
        return gt

    def frame_zero(self, gt0: np.ndarray, camera: Camera, skeleton: Skeleton) -> None:
        not_in_front = np.flatnonzero(~camera.in_front(gt0))
        if not_in_front.size:
            j = int(not_in_front[0])
            z = camera.world_to_camera(gt0[j])[2]
            side = "behind" if z <= 0 else "too close to"
            raise self.fail(
                f"ground_truth[0][{j}] ({skeleton.joints[j]}) is {side} the camera: "
                f"depth {z:.6g} mm, but frame 0 joints must be at least {MIN_DEPTH_MM:g} mm "
                f"in front of it (check camera.R and camera.t, world -> camera)"
            )
        try:
            skeleton.check_bones(gt0)
        except ValueError as exc:
            raise self.fail(f"ground_truth[0]: {exc}") from None


def parse_sidecar(data: Any, path: str | os.PathLike) -> Sidecar:
    """Validate a decoded sidecar (``json.load`` output) -> :class:`Sidecar`.

    Pure: touches no file. ``path`` only names the sidecar in the :class:`ClipError` raised
    for the first problem found. Unknown keys are ignored.
    """
    check = _Validator(Path(path))
    data = check.top_level(data)
    video = check.video(data)
    units = check.units(data["units"])
    fps = check.fps(data["fps"])
    camera = check.camera(data["camera"])
    skeleton = check.skeleton(data["joints"], data["parents"])
    gt = check.ground_truth(data["ground_truth"], skeleton)
    check.frame_zero(gt[0], camera, skeleton)
    gt.setflags(write=False)
    return Sidecar(
        video=video, fps=fps, units=units, camera=camera, skeleton=skeleton, ground_truth=gt
    )


def _reject_duplicates(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


class _DuplicateKey(Exception):
    pass


def read_sidecar(path: str | os.PathLike) -> Sidecar:
    """Read, decode and validate a sidecar file (see :func:`parse_sidecar`)."""
    path = Path(path)
    if not path.exists():
        raise _fail(path, "sidecar not found")
    if not path.is_file():
        raise _fail(path, "sidecar is not a file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise _fail(path, f"cannot read the sidecar: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _fail(
            path, f"sidecar is not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})"
        ) from None
    if not text.strip():
        raise _fail(path, "sidecar is empty; expected a JSON object")
    try:
        data = json.loads(text, object_pairs_hook=_reject_duplicates)
    except json.JSONDecodeError as exc:
        raise _fail(
            path, f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}"
        ) from None
    except _DuplicateKey as exc:
        raise _fail(path, f"not valid JSON for a sidecar: duplicate key {exc.args[0]!r}") from None
    except RecursionError:
        raise _fail(path, "not valid JSON for a sidecar: nested too deeply") from None
    return parse_sidecar(data, path)


# --------------------------------------------------------------------------------------------
# Video


def _open_video(path: Path) -> cv2.VideoCapture:
    if not path.exists():
        raise _fail(path, "video not found")
    if not path.is_file():
        raise _fail(path, "video is not a file")
    if not os.access(path, os.R_OK):
        raise _fail(path, "cannot read the video: permission denied")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise _fail(path, "cannot open as a video (not a video file, damaged, or no codec for it)")
    return cap


def _as_bgr(frame: np.ndarray, path: Path, index: int) -> np.ndarray:
    if frame.dtype != np.uint8:
        raise _fail(path, f"frame {index} has {frame.dtype} pixels; only 8-bit video is supported")
    if frame.ndim == 2:
        return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    if frame.ndim == 3 and frame.shape[2] == 1:
        return cv2.cvtColor(frame[:, :, 0], cv2.COLOR_GRAY2BGR)
    if frame.ndim == 3 and frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR)
    if frame.ndim == 3 and frame.shape[2] == 3:
        return frame
    raise _fail(path, f"frame {index} has an unsupported pixel layout {frame.shape}")


def _check_size(frame: np.ndarray, camera: Camera, path: Path, index: int, sidecar: Path) -> None:
    height, width = frame.shape[:2]
    if (width, height) != camera.image_size:
        w, h = camera.image_size
        raise _fail(
            path,
            f"frame {index} is {width}x{height} pixels, but camera.image_size in "
            f"{sidecar.name} is [{w}, {h}] (width, height)",
        )


def _count_by_grabbing(path: Path) -> int:
    cap = _open_video(path)
    try:
        count = 0
        while cap.grab():
            count += 1
        # A failed grab followed by a good one is a damaged frame, not the end of the video.
        for _ in range(3):
            if cap.grab():
                raise _fail(
                    path,
                    f"frame {count} cannot be decoded but later frames can: the video is damaged",
                )
        return count
    finally:
        cap.release()


def _count_frames(cap: cv2.VideoCapture, path: Path) -> int:
    """Frames in the video; ``cap`` has just read frame 0.

    Trusts CAP_PROP_FRAME_COUNT (exact for MJPG AVI, where a full decode would be slow) when
    the frame it names last can be read and nothing follows it; otherwise (a missing or
    wrong property, as some containers give) counts by grabbing every frame.
    """
    prop = cap.get(cv2.CAP_PROP_FRAME_COUNT)
    if math.isfinite(prop) and 1 <= prop < 2**31:
        count = int(round(prop))
        if count == 1:
            last_ok = True  # frame 0, read by the caller
        else:
            last_ok = bool(cap.set(cv2.CAP_PROP_POS_FRAMES, count - 1)) and cap.read()[0]
        if last_ok and not cap.grab():
            return count
    return _count_by_grabbing(path)


# --------------------------------------------------------------------------------------------
# The clip


@dataclass(frozen=True, eq=False)
class Clip:
    """A loaded clip bundle: the video's path, calibration, joint tree and ground truth.

    ``ground_truth`` is ``(F_gt, K, 3)`` float64 mm (read-only), NaN where unknown, with
    ``F_gt >= 1`` (frame 0 is complete) and ``F_gt <= frame_count``; joints follow
    ``skeleton.joints``.
    """

    sidecar_path: Path
    video_path: Path
    fps: float
    camera: Camera
    skeleton: Skeleton
    ground_truth: np.ndarray
    frame_count: int

    def ground_truth_at(self, frame: int) -> np.ndarray | None:
        """``(K, 3)`` ground truth of ``frame`` (a copy, NaN for missing joints).

        None when the frame has no entry, is null or all-NaN, or lies beyond the ground truth.
        """
        frame = operator.index(frame)
        if frame < 0:
            raise ValueError(f"frame must be >= 0, got {frame}")
        if frame >= len(self.ground_truth):
            return None
        points = self.ground_truth[frame]
        if np.all(np.isnan(points)):
            return None
        return points.copy()

    def frames(
        self, start: int = 0, stop: int | None = None, *, read_ahead: int = 0
    ) -> Iterator[tuple[int, np.ndarray]]:
        """Decode frames ``start`` to ``stop - 1`` in order: ``(index, BGR uint8 (H, W, 3))``.

        Frames before ``start`` are grabbed (not decoded to BGR) to get there. Raises
        ClipError naming the video when a frame cannot be decoded or its size is not
        ``camera.image_size``.

        ``read_ahead > 0`` decodes in a background thread, up to that many frames ahead of
        the caller (OpenCV releases the GIL while it decodes, so decoding overlaps the
        caller's work on a second core). The frames, their order and the errors are the
        same, an error being raised when the caller reaches the frame that failed; closing
        the iterator stops the thread.
        """
        start = operator.index(start)
        stop = self.frame_count if stop is None else operator.index(stop)
        if not 0 <= start <= stop <= self.frame_count:
            raise ValueError(
                f"frames {start}:{stop} is not a range within the video's {self.frame_count} frames"
            )
        read_ahead = operator.index(read_ahead)
        if read_ahead < 0:
            raise ValueError(f"read_ahead must be >= 0, got {read_ahead}")
        frames = self._frames(start, stop)
        return ReadAhead(frames, read_ahead) if read_ahead else frames

    def _frames(self, start: int, stop: int) -> Iterator[tuple[int, np.ndarray]]:
        if start == stop:
            return
        cap = _open_video(self.video_path)
        try:
            for index in range(start):
                if not cap.grab():
                    raise _fail(
                        self.video_path,
                        f"frame {index} cannot be read (while seeking to frame {start} of "
                        f"{self.frame_count})",
                    )
            for index in range(start, stop):
                ok, frame = cap.read()
                if not ok or frame is None:
                    raise _fail(
                        self.video_path,
                        f"frame {index} cannot be decoded (the video has {self.frame_count} "
                        f"frames)",
                    )
                frame = _as_bgr(frame, self.video_path, index)
                _check_size(frame, self.camera, self.video_path, index, self.sidecar_path)
                yield index, frame
        finally:
            cap.release()

    def sha256(self) -> dict[str, str]:
        """SHA-256 hex digests of the video and the sidecar, read in 1 MiB blocks."""
        return {"video": _sha256(self.video_path), "sidecar": _sha256(self.sidecar_path)}


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as stream:
            while block := stream.read(_BLOCK):
                digest.update(block)
    except OSError as exc:
        raise _fail(path, f"cannot read: {exc.strerror or exc}") from None
    return digest.hexdigest()


def _find_video(sidecar: Path, declared: str | None) -> Path:
    if declared is not None:
        video = Path(declared)
        return video if video.is_absolute() else sidecar.parent / video
    candidates = [sidecar.with_suffix(s) for s in VIDEO_SUFFIXES]
    found = [c for c in candidates if c.is_file()]
    if len(found) == 1:
        return found[0]
    if not found:
        raise _fail(
            sidecar,
            f'no video given: the sidecar has no "video" key and there is no '
            f"{sidecar.stem}.avi (or .mp4, .mkv, ...) beside it",
        )
    names = ", ".join(f.name for f in found)
    raise _fail(
        sidecar, f'no "video" key and several videos beside the sidecar ({names}); name one'
    )


def load_clip(video: str | os.PathLike | None, sidecar: str | os.PathLike | None = None) -> Clip:
    """Load and check a clip bundle.

    ``video`` is the video file (its sidecar defaults to the same path with suffix
    ``.json``), or the sidecar itself when it ends in ``.json``, or None to take the video
    from the sidecar's "video" key (relative to the sidecar's folder; without the key, the
    one ``<stem>.avi``/``.mp4``/... beside the sidecar). An explicit ``video`` wins over
    the key.

    Checks the sidecar (see :func:`parse_sidecar`), that the video opens, that its first
    frame decodes at ``camera.image_size``, and that the ground truth is not longer than the
    video. Raises :class:`ClipError` for any problem.
    """
    video_path = None if video is None else Path(os.fspath(video))
    sidecar_path = None if sidecar is None else Path(os.fspath(sidecar))
    if video_path is not None and video_path.suffix.lower() == ".json":
        if sidecar_path is not None:
            raise _fail(video_path, "expected a video, got a .json file (the sidecar is given too)")
        video_path, sidecar_path = None, video_path
    if sidecar_path is None:
        if video_path is None:
            raise ValueError("load_clip needs a video or a sidecar path")
        sidecar_path = video_path.with_suffix(".json")
        if not sidecar_path.exists():
            raise _fail(
                sidecar_path,
                f"sidecar not found: {video_path.name} needs a JSON sidecar with the same "
                f"stem ({sidecar_path.name}) or one named explicitly",
            )

    parsed = read_sidecar(sidecar_path)
    if video_path is None:
        video_path = _find_video(sidecar_path, parsed.video)

    cap = _open_video(video_path)
    try:
        ok, frame = cap.read()
        if not ok or frame is None:
            raise _fail(video_path, "the video has no frames, or its first frame cannot be decoded")
        frame = _as_bgr(frame, video_path, 0)
        _check_size(frame, parsed.camera, video_path, 0, sidecar_path)
        frame_count = _count_frames(cap, video_path)
    finally:
        cap.release()

    gt_frames = len(parsed.ground_truth)
    if gt_frames > frame_count:
        raise _fail(
            sidecar_path,
            f"ground_truth has {gt_frames} frames but the video {video_path.name} has "
            f"{frame_count}; ground_truth[i] is video frame i, so it cannot be longer",
        )
    return Clip(
        sidecar_path=sidecar_path,
        video_path=video_path,
        fps=parsed.fps,
        camera=parsed.camera,
        skeleton=parsed.skeleton,
        ground_truth=parsed.ground_truth,
        frame_count=frame_count,
    )


# --------------------------------------------------------------------------------------------
# Frame ranges

_RANGE = re.compile(r"^\s*(-?\d*)\s*:\s*(-?\d*)\s*$")


def parse_frame_range(text: str, frame_count: int) -> tuple[int, int]:
    """``"A:B"`` -> ``(A, B)``, the half-open frames A..B-1 as in a Python slice.

    ``"A:"`` runs to the end, ``":B"`` starts at 0 and ``":"`` is every frame. Negative
    numbers are refused, as is a range that is empty or reaches past ``frame_count``
    (ValueError with the reason).
    """
    start, stop = split_frame_range(text)
    return bound_frame_range(start, stop, frame_count, text=text)


def split_frame_range(text: str) -> tuple[int, int | None]:
    """``"A:B"`` -> ``(A, B)`` before the video is known: ``(A, None)`` for ``"A:"``.

    Checks what needs no video: the form, no negative numbers, ``A < B`` (ValueError).
    """
    match = _RANGE.match(text)
    if not match:
        raise ValueError(
            f"frame range {text!r} must look like A:B, A: or :B with frame numbers A < B"
        )
    a, b = match.groups()
    if a.startswith("-") or b.startswith("-"):
        raise ValueError(f"frame range {text!r}: negative frame numbers are not allowed")
    start = int(a) if a else 0
    stop = int(b) if b else None
    if stop is not None and stop <= start:
        raise ValueError(f"frame range {text!r} is empty (it needs A < B)")
    return start, stop


def bound_frame_range(
    start: int, stop: int | None, frame_count: int, *, text: str | None = None
) -> tuple[int, int]:
    """``(start, stop)`` of :func:`split_frame_range` within a video of ``frame_count``
    frames: ``stop=None`` becomes ``frame_count``; a range that starts or stops past the
    end is refused (ValueError quoting ``text``, by default ``"start:stop"``)."""
    if text is None:
        text = f"{start}:{'' if stop is None else stop}"
    if frame_count <= 0:
        raise ValueError(f"frame range {text!r} is empty: the video has no frames")
    last = f"0..{frame_count - 1}"
    if start >= frame_count:
        raise ValueError(
            f"frame range {text!r} starts at frame {start}, but the video has {frame_count} "
            f"frames ({last})"
        )
    if stop is None:
        stop = frame_count
    if stop > frame_count:
        raise ValueError(
            f"frame range {text!r} stops at {stop}, but the video has {frame_count} frames "
            f"({last}); the stop is exclusive, so use at most {frame_count} or leave it out"
        )
    return start, stop
