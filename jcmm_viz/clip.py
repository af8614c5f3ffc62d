"""The clip bundle reader: one or more videos OpenCV can decode plus a JSON sidecar.

The sidecar (``jcmm-clip/1``: one video and its camera; ``jcmm-clip/2``: several views, each a
video and its camera) carries the calibration, the joint tree and the ground truth (at least a
complete frame 0, which initialises the tracker). A camera is a JSON object or a HumanEva-I
``.cal`` file (:func:`read_cal`). See docs/clip-format.md for the format.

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
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from jcmm_viz.camera import MIN_DEPTH_MM, Camera
from jcmm_viz.cues import at_level, median_frame, sample_indices
from jcmm_viz.errors import ClipError
from jcmm_viz.readahead import ReadAhead
from jcmm_viz.skeleton import MIN_BONE_MM, Skeleton

__all__ = [
    "SCHEMA",
    "SCHEMA_2",
    "SCHEMAS",
    "MIN_BONE_MM",
    "VIDEO_SUFFIXES",
    "CAL_NUMBERS",
    "Clip",
    "View",
    "Sidecar",
    "ViewSpec",
    "load_clip",
    "read_cal",
    "parse_cal",
    "read_background",
    "check_background",
    "read_sidecar",
    "parse_sidecar",
    "parse_frame_range",
    "split_frame_range",
    "bound_frame_range",
    "file_sha256",
]

#: The one-view sidecar schema.
SCHEMA = "jcmm-clip/1"
#: The multi-view sidecar schema: ``views`` instead of ``video`` and ``camera``.
SCHEMA_2 = "jcmm-clip/2"
#: Every schema this reader understands.
SCHEMAS = (SCHEMA, SCHEMA_2)

#: Suffixes tried, in this order, for ``<stem>.<suffix>`` beside a sidecar without "video".
#: The highest frame rate a sidecar may give (a high-speed camera's; beyond it ``fps`` is a
#: mistake, and the recording's time line, frame / fps, would be meaningless).
MAX_FPS = 100_000.0
#: The lowest: a frame every 1000 s (a time-lapse's); below it the recording's time line in
#: nanoseconds, frame / fps, overflows within a long clip.
MIN_FPS = 0.001
VIDEO_SUFFIXES = (".avi", ".mp4", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv")
#: A ``background`` file with one of these suffixes is an image (read with ``cv2.imread``);
#: any other is a video, whose frames' median is the background.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")

_REQUIRED_KEYS = ("schema", "fps", "units", "camera", "joints", "parents", "ground_truth")
_REQUIRED_KEYS_2 = ("schema", "fps", "units", "views", "joints", "parents", "ground_truth")
_REQUIRED_CAMERA_KEYS = ("image_size", "K", "R", "t")
_REQUIRED_VIEW_KEYS = ("name", "video", "camera")
#: The name of a ``jcmm-clip/1`` clip's one view.
ONE_VIEW_NAME = "camera"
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
class ViewSpec:
    """One view as the sidecar writes it (before any file is opened).

    ``video`` is the file name as written (``jcmm-clip/1``: None when the key is absent);
    ``camera`` the validated :class:`Camera`, or the path of a ``.cal`` file as written (the
    camera is read, with the video's image size, by :func:`load_clip`); ``location`` the
    view's JSON location (``"views[1]"``; ``""`` for the one view of ``jcmm-clip/1``).
    """

    name: str
    video: str | None
    camera: Camera | str
    frame_offset: int = 0
    location: str = ""
    background: str | None = None  # the background image or video as written, if any

    @property
    def camera_location(self) -> str:
        """The JSON location of the camera: ``camera`` or ``views[i].camera``."""
        return f"{self.location}.camera" if self.location else "camera"

    @property
    def background_location(self) -> str:
        """The JSON location of the background: ``background`` or ``views[i].background``."""
        return f"{self.location}.background" if self.location else "background"


@dataclass(frozen=True, eq=False)
class Sidecar:
    """The validated content of a sidecar (what :func:`parse_sidecar` returns).

    ``video`` is the first view's "video" value as written (None when absent); ``camera``
    the first view's camera (None when it is a ``.cal`` file, read with the video);
    ``views`` every view in the sidecar's order (``jcmm-clip/1``: one, named ``"camera"``);
    ``ground_truth`` is ``(F_gt, K, 3)`` float64 with NaN where unknown, ``F_gt >= 1``.
    """

    video: str | None
    fps: float
    units: str
    camera: Camera | None
    skeleton: Skeleton
    ground_truth: np.ndarray
    views: tuple[ViewSpec, ...] = ()
    schema: str = SCHEMA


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
        if schema not in SCHEMAS:
            shown = _short(json.dumps(schema)) if isinstance(schema, str) else _describe(schema)
            raise self.fail(
                f"schema is {shown}, but this reader understands only {SCHEMA!r} and {SCHEMA_2!r}"
            )
        if schema == SCHEMA_2:
            for key in ("video", "camera", "background"):
                if key in data:
                    raise self.fail(
                        f"{key} is a {SCHEMA} key; in {SCHEMA_2} each view has its own "
                        f"(views[i].{key})"
                    )
        for key in _REQUIRED_KEYS if schema == SCHEMA else _REQUIRED_KEYS_2:
            self.require(data, key)
        return data

    def video(self, data: dict, location: str = "video") -> str | None:
        video = data.get("video")
        if video is None:
            return None
        if not isinstance(video, str) or not video.strip():
            raise self.fail(
                f"{location} must be a file name (relative to the sidecar's folder), "
                f"got {_describe(video)}"
            )
        return video

    def background(self, data: dict, location: str = "background") -> str | None:
        background = data.get("background")
        if background is None:
            return None
        if not isinstance(background, str) or not background.strip():
            raise self.fail(
                f"{location} must be the file name of an image or a video (relative to the "
                f"sidecar's folder), got {_describe(background)}"
            )
        return background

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
        if fps < MIN_FPS:
            raise self.fail(
                f"fps must be at least {MIN_FPS:g} (frames per second of the video), "
                f"got {_json_number(value)}"
            )
        if fps > MAX_FPS:
            raise self.fail(
                f"fps must be at most {MAX_FPS:g} (frames per second of the video), "
                f"got {_json_number(value)}"
            )
        return fps

    # The camera and the joint tree check their own rules; the reader turns the JSON into
    # their parameters (numbers, the shapes the format defines) and their ValueError into
    # a ClipError at the JSON location.

    def image_size(self, value: Any, camera: str = "camera") -> list[float]:
        location = f"{camera}.image_size"
        if _list_shape(value) != (2,):
            raise self.fail(
                f"{location} must be [width, height], two positive integers (pixels), "
                f"got {_describe(value)}"
            )
        return [self.number(item, f"{location}[{i}]") for i, item in enumerate(value)]

    def distortion(self, value: Any, camera: str = "camera") -> np.ndarray:
        if value is None:
            return np.zeros(5)
        shape = _list_shape(value)
        if shape is None or len(shape) != 1 or shape[0] < 4:
            got = f"shape {shape}" if shape else _describe(value)
            raise self.fail(
                f"{camera}.dist must be an array of 5 numbers [k1, k2, p1, p2, k3] (or 4, "
                f"k3 = 0), got {got}"
            )
        return self.array(value, shape, f"{camera}.dist", "an array of numbers")

    def camera(self, value: Any, location: str = "camera") -> Camera | str:
        """A camera object -> :class:`Camera`; the path of a ``.cal`` file -> the path as
        written (read later, with its video's image size)."""
        if isinstance(value, str):
            if not value.strip() or Path(value.strip()).suffix.lower() != ".cal":
                raise self.fail(
                    f"{location} must be an object or the path of a .cal file (relative to "
                    f"the sidecar's folder), got {_describe(value)}"
                )
            return value
        if not isinstance(value, dict):
            raise self.fail(
                f"{location} must be an object (or the path of a .cal file), got {_describe(value)}"
            )
        for key in _REQUIRED_CAMERA_KEYS:
            self.require(value, key, location)
        image_size = self.image_size(value["image_size"], location)
        K = self.array(value["K"], (3, 3), f"{location}.K", "a 3x3 array of numbers")
        R = self.array(
            value["R"], (3, 3), f"{location}.R", "a 3x3 rotation matrix (world -> camera)"
        )
        t = self.array(value["t"], (3,), f"{location}.t", "an array of 3 numbers [tx, ty, tz] (mm)")
        dist = self.distortion(value.get("dist"), location)
        try:
            return Camera.from_calibration(K=K, R=R, t=t, image_size=image_size, dist=dist)
        except ValueError as exc:
            raise self.fail(f"{location}.{exc}") from None

    def frame_offset(self, value: Any, location: str) -> int:
        if value is None:
            return 0
        offset = self.number(value, location)
        if not offset.is_integer():
            raise self.fail(f"{location} must be a whole number of frames, got {_describe(value)}")
        if offset < 0:
            raise self.fail(
                f"{location} must be >= 0 (view frame = clip frame + frame_offset, and clip "
                f"frame 0 must be in every view), got {_json_number(value)}; give the other "
                f"views a positive offset instead"
            )
        return int(offset)

    def views(self, value: Any) -> tuple[ViewSpec, ...]:
        if not isinstance(value, list):
            raise self.fail(
                f'views must be an array of views ({{"name", "video", "camera"}}), '
                f"got {_describe(value)}"
            )
        if not value:
            raise self.fail(f"views is empty; a {SCHEMA_2} clip needs at least one view")
        seen: dict[str, int] = {}
        videos: dict[str, int] = {}
        out = []
        for i, entry in enumerate(value):
            location = f"views[{i}]"
            if not isinstance(entry, dict):
                raise self.fail(
                    f"{location} must be an object with name, video and camera, "
                    f"got {_describe(entry)}"
                )
            for key in _REQUIRED_VIEW_KEYS:
                self.require(entry, key, location)
            name = entry["name"]
            if not isinstance(name, str) or not name.strip():
                raise self.fail(
                    f"{location}.name must be a non-empty string, got {_describe(name)}"
                )
            if "," in name:
                raise self.fail(
                    f"{location}.name {name!r} contains a comma, which separates the names "
                    f"given to --views"
                )
            if name in seen:
                raise self.fail(
                    f"{location}.name {name!r} is also the name of views[{seen[name]}]; "
                    f"view names must be unique"
                )
            seen[name] = i
            video = self.video(entry, f"{location}.video")
            if video is None:
                raise self.fail(f"{location}.video must be a file name, got null")
            # One camera's images read through another's calibration is a copied entry,
            # never a second view: it would count the same evidence twice.
            key = os.path.normpath(video)
            if key in videos:
                raise self.fail(
                    f"{location}.video {video!r} is also the video of views[{videos[key]}]; "
                    f"each view needs its own camera's video"
                )
            videos[key] = i
            camera = self.camera(entry["camera"], f"{location}.camera")
            offset = self.frame_offset(entry.get("frame_offset"), f"{location}.frame_offset")
            background = self.background(entry, f"{location}.background")
            out.append(ViewSpec(name, video, camera, offset, location, background))
        return tuple(out)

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

    def in_front(
        self,
        gt: np.ndarray,
        camera: Camera,
        skeleton: Skeleton,
        which: str = "the camera",
        check: str = "camera.R and camera.t",
    ) -> None:
        """Every known ground-truth joint in front of ``camera`` (``which`` names it in the
        message, ``check`` says where its extrinsics are written). ``gt`` is ``(F, K, 3)``
        (or frame 0 alone, ``(K, 3)``); the first joint that is not, frame by frame, is
        refused with its frame: a pose behind the camera can be neither seen nor scored."""
        gt = np.asarray(gt, dtype=np.float64)
        if gt.ndim == 2:
            gt = gt[None]
        known = np.isfinite(gt).all(axis=-1)
        not_in_front = np.argwhere(known & ~camera.in_front(np.where(known[..., None], gt, 0.0)))
        if not not_in_front.size:
            return
        f, j = (int(v) for v in not_in_front[0])
        z = camera.world_to_camera(gt[f, j])[2]
        side = "behind" if z <= 0 else "too close to"
        rule = "frame 0 joints" if f == 0 else "ground-truth joints (of every frame)"
        raise self.fail(
            f"ground_truth[{f}][{j}] ({skeleton.joints[j]}) is {side} {which}: "
            f"depth {z:.6g} mm, but {rule} must be at least {MIN_DEPTH_MM:g} mm "
            f"in front of it (check {check}, world -> camera)"
        )

    def bones(self, gt0: np.ndarray, skeleton: Skeleton) -> None:
        try:
            skeleton.check_bones(gt0)
        except ValueError as exc:
            raise self.fail(f"ground_truth[0]: {exc}") from None

    def frame_zero(self, gt: np.ndarray, views: tuple[ViewSpec, ...], skeleton: Skeleton) -> None:
        """The in-front rule (every frame) for every camera known without its video (a
        ``.cal`` camera is checked by :func:`load_clip`, once read), then frame 0's bones."""
        for view in views:
            if isinstance(view.camera, Camera):
                self.in_front(gt, view.camera, skeleton, *_camera_words(view))
        self.bones(gt[0], skeleton)


def _camera_words(view: ViewSpec, cal: Path | None = None) -> tuple[str, str]:
    """How the frame-0 message names a view's camera and where its extrinsics are written."""
    if cal is not None:
        which = "the camera" if not view.location else f"the camera of view {view.name}"
        return f"{which} ({cal.name})", f"Rc_ext and Tc_ext in {cal.name}"
    if not view.location:
        return "the camera", "camera.R and camera.t"
    where = view.camera_location
    return f"the camera of view {view.name} ({where})", f"{where}.R and {where}.t"


def parse_sidecar(data: Any, path: str | os.PathLike) -> Sidecar:
    """Validate a decoded sidecar (``json.load`` output) -> :class:`Sidecar`.

    Pure: touches no file. ``path`` only names the sidecar in the :class:`ClipError` raised
    for the first problem found. Unknown keys are ignored.
    """
    return _parse_sidecar(data, path)


def _parse_sidecar(data: Any, path: str | os.PathLike, *, frame_zero: bool = True) -> Sidecar:
    check = _Validator(Path(path))
    data = check.top_level(data)
    schema = data["schema"]
    units = check.units(data["units"])
    fps = check.fps(data["fps"])
    if schema == SCHEMA:
        video = check.video(data)
        camera = check.camera(data["camera"])
        views = (ViewSpec(ONE_VIEW_NAME, video, camera, background=check.background(data)),)
    else:
        views = check.views(data["views"])
    skeleton = check.skeleton(data["joints"], data["parents"])
    gt = check.ground_truth(data["ground_truth"], skeleton)
    if frame_zero:
        check.frame_zero(gt, views, skeleton)
    else:  # the cameras are replaced by the caller's, which checks them
        check.bones(gt[0], skeleton)
    gt.setflags(write=False)
    first = views[0]
    return Sidecar(
        video=first.video,
        fps=fps,
        units=units,
        camera=first.camera if isinstance(first.camera, Camera) else None,
        skeleton=skeleton,
        ground_truth=gt,
        views=views,
        schema=schema,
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


class _HugeInteger(Exception):
    pass


#: The most digits an integer in a sidecar may have (Python refuses to convert more than
#: 4300 by default; a float64 holds at most 309 before the point).
MAX_INT_DIGITS = 400


def _parse_int(text: str) -> int:
    digits = len(text.lstrip("-"))
    if digits > MAX_INT_DIGITS:
        raise _HugeInteger(digits)
    return int(text)


def read_sidecar(path: str | os.PathLike) -> Sidecar:
    """Read, decode and validate a sidecar file (see :func:`parse_sidecar`)."""
    return _read_sidecar(path)


def _read_sidecar(path: str | os.PathLike, *, frame_zero: bool = True) -> Sidecar:
    path = Path(path)
    text = _read_text(path, "sidecar")
    if not text.strip():
        raise _fail(path, "sidecar is empty; expected a JSON object")
    try:
        data = json.loads(text, object_pairs_hook=_reject_duplicates, parse_int=_parse_int)
    except _HugeInteger as exc:
        raise _fail(
            path,
            f"not valid JSON for a sidecar: an integer of {exc.args[0]} digits "
            f"(at most {MAX_INT_DIGITS}); no number in a sidecar is that large",
        ) from None
    except json.JSONDecodeError as exc:
        raise _fail(
            path, f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}"
        ) from None
    except _DuplicateKey as exc:
        raise _fail(path, f"not valid JSON for a sidecar: duplicate key {exc.args[0]!r}") from None
    except RecursionError:
        raise _fail(path, "not valid JSON for a sidecar: nested too deeply") from None
    return _parse_sidecar(data, path, frame_zero=frame_zero)


# --------------------------------------------------------------------------------------------
# HumanEva-I .cal cameras

#: The numbers of a ``.cal`` camera, in file order: (name, count).
_CAL_FIELDS = (("fc", 2), ("cc", 2), ("alpha_c", 1), ("kc", 5), ("Rc_ext", 9), ("Tc_ext", 3))
#: How many numbers a ``.cal`` file holds.
CAL_NUMBERS = sum(n for _, n in _CAL_FIELDS)
_CAL_LAYOUT = ", ".join(f"{name} {n}" for name, n in _CAL_FIELDS)
# What each Camera parameter is made of, in the .cal's words (for Camera's ValueError).
_CAL_TERMS = {
    "K": "K = [[fc1, alpha_c*fc1, cc1], [0, fc2, cc2], [0, 0, 1]]",
    "R": "R is Rc_ext",
    "t": "t is Tc_ext",
    "dist": "dist is kc",
}
_CAL_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def _cal_field(index: int) -> str:
    for name, n in _CAL_FIELDS:
        if index < n:
            return name if n == 1 else f"{name}[{index}]"
        index -= n
    return "beyond the last field"


def parse_cal(text: str, path: str | os.PathLike, image_size: Any) -> Camera:
    """The camera of a HumanEva-I ``.cal`` file's text (pure; ``path`` names it in errors).

    22 whitespace-separated numbers: ``fc`` (2), ``cc`` (2), ``alpha_c`` (1), ``kc`` (5,
    OpenCV's ``k1 k2 p1 p2 k3``), ``Rc_ext`` (9, row-major), ``Tc_ext`` (3, mm). ``K =
    [[fc1, alpha_c*fc1, cc1], [0, fc2, cc2], [0, 0, 1]]``, ``x_cam = Rc_ext x_world +
    Tc_ext``. The file has no image size: ``image_size`` (width, height) is the video's.
    Raises ClipError naming the file; the camera's rules are :class:`Camera`'s.
    """
    tokens = text.split()
    for i, token in enumerate(tokens):
        if not _CAL_NUMBER.match(token):
            raise _fail(
                path, f"number {i + 1} ({_cal_field(i)}) is {_short(repr(token), 30)}, not a number"
            )
    if len(tokens) != CAL_NUMBERS:
        raise _fail(
            path,
            f"a .cal camera has {CAL_NUMBERS} numbers ({_CAL_LAYOUT}), but this file has "
            f"{len(tokens)}",
        )
    values = np.array([float(t) for t in tokens])
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        i = int(bad[0])
        raise _fail(path, f"number {i + 1} ({_cal_field(i)}) is too large: {tokens[i]}")
    fc, cc, alpha, kc, rot, trans = np.split(values, np.cumsum([n for _, n in _CAL_FIELDS])[:-1])
    K = np.array([[fc[0], alpha[0] * fc[0], cc[0]], [0.0, fc[1], cc[1]], [0.0, 0.0, 1.0]])
    try:
        return Camera.from_calibration(
            K=K, R=rot.reshape(3, 3), t=trans, image_size=image_size, dist=kc
        )
    except ValueError as exc:
        message = str(exc)
        term = _CAL_TERMS.get(re.split(r"[\s\[]", message, maxsplit=1)[0])
        raise _fail(path, f"{message} ({term})" if term else message) from None


def read_cal(path: str | os.PathLike, image_size: Any) -> Camera:
    """Read a HumanEva-I ``.cal`` camera file (see :func:`parse_cal`); ``image_size``
    (width, height) is the video's, the file has none. Raises ClipError naming the file."""
    path = Path(path)
    not_text = "not a .cal text file (byte 0x{byte:02x} at offset {offset} is not UTF-8)"
    return parse_cal(_read_text(path, "camera file", not_text), path, image_size)


def _read_text(
    path: Path,
    what: str,
    not_text: str = "{what} is not UTF-8 text (byte 0x{byte:02x} at offset {offset})",
) -> str:
    """The UTF-8 text of the file ``path`` (a BOM allowed); ClipError ``"<path>: <what> not
    found"``, ``... is not a file``, ``cannot read the <what>``, or ``not_text`` (formatted with
    ``what``, the first bad ``byte`` and its ``offset``)."""
    if not path.exists():
        raise _fail(path, f"{what} not found")
    if not path.is_file():
        raise _fail(path, f"{what} is not a file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise _fail(path, f"cannot read the {what}: {exc.strerror or exc}") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        message = not_text.format(what=what, byte=raw[exc.start], offset=exc.start)
        raise _fail(path, message) from None


# --------------------------------------------------------------------------------------------
# Video


#: Frames of at least this many pixels (1280x720 and up) decode with one FFmpeg thread per
#: core and view when a clip has several views (:meth:`Clip._decoder_threads`).
LARGE_FRAME_PIXELS = 1280 * 720


def _usable_cores() -> int:
    """The cores this process may run on: its affinity where the OS tells it (a container
    or ``taskset`` may allow fewer than the machine has), else ``os.cpu_count()``."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on macOS or Windows
        return os.cpu_count() or 1


def _opencv_path(path: Path) -> str:
    """``path`` as OpenCV takes it. A name that is not valid UTF-8 (Python keeps its bytes as
    surrogates) crashes OpenCV's VideoCapture with a segmentation fault, so it is refused."""
    text = str(path)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise _fail(
            path, "the file name is not valid UTF-8, which OpenCV cannot open; rename the file"
        ) from None
    return text


def _open_video(path: Path, threads: int = 0) -> cv2.VideoCapture:
    """``path`` opened for decoding; ``threads`` > 0 asks FFmpeg for that many decoding
    threads (0: its own choice, one per core), falling back to any backend that opens it.
    The frames are the same either way."""
    if not path.exists():
        raise _fail(path, "video not found")
    if not path.is_file():
        raise _fail(path, "video is not a file")
    if not os.access(path, os.R_OK):
        raise _fail(path, "cannot read the video: permission denied")
    cap = None
    name = _opencv_path(path)
    threads_property = getattr(cv2, "CAP_PROP_N_THREADS", None)  # not in every OpenCV
    if threads > 0 and threads_property is not None:
        cap = cv2.VideoCapture(name, cv2.CAP_FFMPEG, [threads_property, int(threads)])
        if not cap.isOpened():
            cap.release()
            cap = None
    if cap is None:
        cap = cv2.VideoCapture(name)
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


def _check_size(frame: np.ndarray, camera: Camera, path: Path, index: int, where: str) -> None:
    """The frame's size is the camera's; ``where`` says where that size is written."""
    height, width = frame.shape[:2]
    if (width, height) != camera.image_size:
        w, h = camera.image_size
        raise _fail(
            path,
            f"frame {index} is {width}x{height} pixels, but {where} is [{w}, {h}] (width, height)",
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


def _frames_at(
    cap: cv2.VideoCapture, path: Path, indices: Sequence[int], total: int
) -> Iterator[tuple[int, np.ndarray]]:
    """``(index, BGR frame)`` for the ascending file frames ``indices`` of the video ``cap``
    has just opened: the frames before each one are grabbed, not converted. ClipError naming
    ``path`` and the frame that cannot be read or decoded (the video has ``total``)."""
    position = 0  # the next file frame the capture gives
    for wanted in indices:
        for skipped in range(position, wanted):
            if not cap.grab():
                raise _fail(
                    path,
                    f"frame {skipped} cannot be read (while seeking to frame {wanted} of {total})",
                )
        ok, frame = cap.read()
        position = wanted + 1
        if not ok or frame is None:
            raise _fail(path, f"frame {wanted} cannot be decoded (the video has {total} frames)")
        yield wanted, _as_bgr(frame, path, wanted)


# --------------------------------------------------------------------------------------------
# Background images


def _background_file(path: Path, where: str) -> None:
    if not path.exists():
        raise _fail(path, f"background not found ({where})")
    if not path.is_file():
        raise _fail(path, f"background is not a file ({where})")
    if not os.access(path, os.R_OK):
        raise _fail(path, f"cannot read the background: permission denied ({where})")


def _is_image(path: Path) -> bool:
    return path.suffix.lower() in IMAGE_SUFFIXES


def _read_image(path: Path, where: str) -> np.ndarray:
    try:
        raw = np.fromfile(path, np.uint8)
    except OSError as exc:
        raise _fail(path, f"cannot read the background: {exc.strerror or exc} ({where})") from None
    image = cv2.imdecode(raw, cv2.IMREAD_COLOR) if raw.size else None
    if image is None:
        raise _fail(
            path,
            f"cannot decode the background as an image (not an image file, damaged, or a "
            f"format OpenCV cannot read) ({where})",
        )
    return _as_bgr(image, path, 0)


def _background_size(image: np.ndarray, path: Path, image_size, where: str, frame: str) -> None:
    height, width = image.shape[:2]
    w, h = (int(v) for v in image_size)
    if (width, height) != (w, h):
        raise _fail(
            path,
            f"the background{frame} is {width}x{height} pixels, not the camera's image_size "
            f"[{w}, {h}] (width, height) ({where})",
        )


def check_background(path: str | os.PathLike, image_size, where: str = "background") -> None:
    """The background file ``path`` is there and decodes at ``image_size`` ``(width,
    height)``: an image (a suffix in :data:`IMAGE_SUFFIXES`), or a video whose first frame
    does. ClipError naming the file, with ``where`` (the sidecar key that names it)."""
    path = Path(path)
    _background_file(path, where)
    if _is_image(path):
        _background_size(_read_image(path, where), path, image_size, where, "")
        return
    cap = _open_background_video(path, where)
    try:
        ok, frame = cap.read()
        if not ok or frame is None:
            raise _fail(path, f"the background video has no frames that decode ({where})")
        _background_size(_as_bgr(frame, path, 0), path, image_size, where, " video's frame 0")
    finally:
        cap.release()


def _open_background_video(path: Path, where: str) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(_opencv_path(path))
    if not cap.isOpened():
        cap.release()
        raise _fail(
            path,
            f"cannot open the background as an image or a video (an image needs one of the "
            f"suffixes {', '.join(IMAGE_SUFFIXES)}; a video a codec OpenCV has) ({where})",
        )
    return cap


def read_background(
    path: str | os.PathLike, image_size, frames: int = 25, where: str = "background"
) -> np.ndarray:
    """A view's background image ``(H, W, 3)`` uint8 BGR from the file ``path``: an image
    as it is, or the per-pixel (lower) median of ``frames`` frames spread evenly over a
    video (all of them when it has fewer; :func:`jcmm_viz.cues.median_frame`). Checked as
    :func:`check_background`; a frame that cannot be decoded is named."""
    path = Path(path)
    _background_file(path, where)
    if _is_image(path):
        image = _read_image(path, where)
        _background_size(image, path, image_size, where, "")
        return image
    cap = _open_background_video(path, where)
    try:
        ok, frame = cap.read()
        if not ok or frame is None:
            raise _fail(path, f"the background video has no frames that decode ({where})")
        total = _count_frames(cap, path)
    finally:
        cap.release()
    cap = _open_background_video(path, where)
    images = []
    try:
        for index, frame in _frames_at(cap, path, sample_indices(total, frames), total):
            _background_size(frame, path, image_size, where, f" video's frame {index}")
            images.append(frame)
    finally:
        cap.release()
    return median_frame(images)


# --------------------------------------------------------------------------------------------
# The clip


@dataclass(frozen=True)
class View:
    """One view of a clip: a video and its calibrated camera.

    View frame = clip frame + ``frame_offset``; ``frame_count`` is the number of frames in
    the video file itself. A ``jcmm-clip/1`` clip has one view, named ``"camera"``.
    """

    name: str
    video_path: Path
    camera: Camera
    frame_offset: int = 0
    frame_count: int = 0
    #: The view's background (an image, or a video whose frames' median it is), when the
    #: clip gives one: the foreground cue uses it instead of learning one from the clip.
    background_path: Path | None = None
    #: The HumanEva-I ``.cal`` file the camera was read from (None: the sidecar's numbers).
    camera_path: Path | None = None


def _common_frames(views: tuple[View, ...], sidecar: Path) -> tuple[int, tuple[str, ...]]:
    """The clip frames every view has, and the note saying so when the views differ."""
    lengths = [view.frame_count - view.frame_offset for view in views]
    count = min(lengths)
    if len(set(lengths)) == 1:
        return count, ()
    listed = ", ".join(
        f"{view.name}: {n}"
        + (f" = {view.frame_count} - frame_offset {view.frame_offset}" if view.frame_offset else "")
        for view, n in zip(views, lengths, strict=True)
    )
    return count, (
        f"{sidecar}: the views have different lengths ({listed} clip frames); the clip is "
        f"the {count} frames all of them have",
    )


def _chosen(names: Sequence[str], available: Sequence[str], sidecar: Path) -> list[str]:
    """``names`` checked against the views' names: ClipError for none, unknown or repeated."""
    names = [names] if isinstance(names, str) else list(names)
    listed = ", ".join(available)
    if not names:
        raise _fail(sidecar, f"no views chosen; the views are {listed}")
    unknown = [n for n in names if n not in available]
    if unknown:
        which = "no view named" if len(unknown) == 1 else "no views named"
        shown = ", ".join(repr(n) for n in unknown)
        raise _fail(sidecar, f"{which} {shown}; the views are {listed}")
    repeated = sorted({n for n in names if names.count(n) > 1}, key=names.index)
    if repeated:
        raise _fail(sidecar, f"view {repeated[0]!r} is chosen twice")
    return names


@dataclass(frozen=True, eq=False)
class Clip:
    """A loaded clip bundle: its views (videos and calibrations), joint tree and ground truth.

    ``views`` holds every view in order (``jcmm-clip/1``: one); ``camera`` and
    ``video_path`` are the first view's. ``frame_count`` is the number of clip frames every
    view has. ``ground_truth`` is ``(F_gt, K, 3)`` float64 mm (read-only), NaN where unknown,
    with ``F_gt >= 1`` (frame 0 is complete) and ``F_gt <= frame_count``; joints follow
    ``skeleton.joints``; ``ground_truth[i]`` is clip frame i. ``notes`` are one-line remarks
    to show the user once (the views' lengths differ, ...).

    Built without ``views``, the clip has one view of ``video_path`` and ``camera``; a
    ``camera`` or ``video_path`` other than the first view's (``dataclasses.replace(clip,
    camera=...)``) replaces the first view's.
    """

    sidecar_path: Path
    video_path: Path
    fps: float
    camera: Camera
    skeleton: Skeleton
    ground_truth: np.ndarray
    frame_count: int
    views: tuple[View, ...] = ()
    notes: tuple[str, ...] = ()
    #: Other files the clip was read from (a HumanEva-I trial's ``.ofs`` syncs, a joint map).
    sources: tuple[Path, ...] = ()

    def __post_init__(self) -> None:
        views = tuple(self.views)
        if not views:
            views = (View(ONE_VIEW_NAME, self.video_path, self.camera, 0, self.frame_count),)
        elif views[0].camera is not self.camera or views[0].video_path != self.video_path:
            views = (replace(views[0], camera=self.camera, video_path=self.video_path),) + views[1:]
        object.__setattr__(self, "views", views)
        object.__setattr__(self, "notes", tuple(self.notes))

    @property
    def input_files(self) -> tuple[Path, ...]:
        """Every file the clip was read from, once each: the sidecar (a trial's ``.c3d``),
        each view's video, background and ``.cal``, and :attr:`sources`. No output of a run
        may be one of them."""
        files = [self.sidecar_path]
        for view in self.views:
            files += [view.video_path, view.background_path, view.camera_path]
        files += self.sources
        return tuple(dict.fromkeys(Path(p) for p in files if p is not None))

    @property
    def title(self) -> str:
        """What to call the clip where a run is shown: its video's file name (``clip.avi``),
        or with several views the sidecar's and the views' names (``demo.json (4 views: cam01,
        cam02, cam03, cam04)``): the first view's video alone would read as a one-view run."""
        if len(self.views) == 1:
            return Path(self.video_path).name
        names = ", ".join(view.name for view in self.views)
        return f"{Path(self.sidecar_path).name} ({len(self.views)} views: {names})"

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
        self,
        start: int = 0,
        stop: int | None = None,
        *,
        read_ahead: int = 0,
        level: float | None = None,
    ) -> Iterator[tuple[int, np.ndarray]]:
        """Decode the first view's frames for clip frames ``start`` to ``stop - 1`` in order:
        ``(index, BGR uint8 (H, W, 3))``.

        Frames before ``start`` are grabbed (not decoded to BGR) to get there. Raises
        ClipError naming the video when a frame cannot be decoded or its size is not
        ``camera.image_size``.

        ``read_ahead > 0`` decodes in a background thread, up to that many frames ahead of
        the caller (OpenCV releases the GIL while it decodes, so decoding overlaps the
        caller's work on a second core). The frames, their order and the errors are the
        same, an error being raised when the caller reaches the frame that failed; closing
        the iterator stops the thread.

        ``level``: each frame averaged down to that pyramid level
        (:func:`jcmm_viz.cues.at_level`) where it is decoded, in the read-ahead thread.
        """
        start, stop, read_ahead = self._checked_range(start, stop, read_ahead)
        frames = self._decode(0, start, stop, level)
        return ReadAhead(frames, read_ahead) if read_ahead else frames

    def view_frames(
        self,
        start: int = 0,
        stop: int | None = None,
        *,
        read_ahead: int = 0,
        levels: Sequence[float] | None = None,
    ) -> Iterator[tuple[int, tuple[np.ndarray, ...]]]:
        """Every view's frames for clip frames ``start`` to ``stop - 1``: ``(index, images)``
        with one BGR uint8 image per view, in ``views`` order (view frame = clip frame +
        its ``frame_offset``).

        As :meth:`frames`, for each view; ``read_ahead > 0`` decodes each view in a thread
        of its own, up to that many frames ahead, so the views decode in parallel. An error
        of any view is raised when the caller reaches the frame that failed; closing the
        iterator stops every thread. ``levels``: each view's pyramid level, its frames
        averaged down to it where they are decoded (as :meth:`frames`' ``level``).
        """
        start, stop, read_ahead = self._checked_range(start, stop, read_ahead)
        count = len(self.views)
        levels = [None] * count if levels is None else list(levels)
        if len(levels) != count:
            raise ValueError(f"{len(levels)} levels for {count} views")
        streams = [self._decode(v, start, stop, levels[v]) for v in range(count)]
        if read_ahead:
            streams = [ReadAhead(stream, read_ahead) for stream in streams]
        return _together(streams)

    def sampled_frames(self, v: int, indices: Sequence[int]) -> Iterator[tuple[int, np.ndarray]]:
        """View ``v``'s frames at the clip frames ``indices`` (in ascending order, within the
        clip), the others between them grabbed but not converted. Errors as :meth:`frames`."""
        indices = sorted(set(operator.index(i) for i in indices))
        if indices and (indices[0] < 0 or indices[-1] >= self.frame_count):
            raise ValueError(f"frames {indices[0]}..{indices[-1]} are not within the clip")
        return self._decode_at(v, indices)

    def _checked_range(self, start: int, stop: int | None, read_ahead: int) -> tuple[int, int, int]:
        start = operator.index(start)
        stop = self.frame_count if stop is None else operator.index(stop)
        if not 0 <= start <= stop <= self.frame_count:
            whose = "video's" if len(self.views) == 1 else "clip's"
            raise ValueError(
                f"frames {start}:{stop} is not a range within the {whose} {self.frame_count} frames"
            )
        read_ahead = operator.index(read_ahead)
        if read_ahead < 0:
            raise ValueError(f"read_ahead must be >= 0, got {read_ahead}")
        return start, stop, read_ahead

    def _size_source(self, view: View) -> str:
        if len(self.views) == 1 and view.name == ONE_VIEW_NAME:
            return f"camera.image_size in {self.sidecar_path.name}"
        return f"the image_size of view {view.name}'s camera ({self.sidecar_path.name})"

    def _decode(
        self, v: int, start: int, stop: int, level: float | None = None
    ) -> Iterator[tuple[int, np.ndarray]]:
        """View ``v``'s frames for clip frames ``start .. stop - 1``, at ``level`` if given."""
        frames = self._decode_at(v, range(start, stop))
        if level is None:
            return frames
        size = self.views[v].camera.image_size
        return ((index, at_level(frame, size, level)) for index, frame in frames)

    def _decoder_threads(self, view: View) -> int:
        # The views decode in parallel, each in a thread of its own (view_frames, the
        # background), so for large frames FFmpeg's own threads per view only contend for the
        # same cores: on the real footage (4 views of 1080x1920 H.264, 2 cores) one each
        # saved 1-6 ms a frame end to end, in paired sittings. Small frames gain from FFmpeg's
        # threads still (2 rendered 640x480 MJPG views: 5.6-5.8 ms with them, 6.0-6.3 with one).
        width, height = view.camera.image_size
        if len(self.views) == 1 or width * height < LARGE_FRAME_PIXELS:
            return 0
        return max(1, _usable_cores() // len(self.views))

    def _decode_at(self, v: int, indices: Sequence[int]) -> Iterator[tuple[int, np.ndarray]]:
        """View ``v``'s frames at the ascending clip frames ``indices`` (its file frames
        shifted by its offset; messages give the file's frame numbers): the file frames
        before each one are grabbed, not converted."""
        if not len(indices):
            return
        view = self.views[v]
        path, offset, total = view.video_path, view.frame_offset, view.frame_count
        where = self._size_source(view)
        cap = _open_video(path, self._decoder_threads(view))
        try:
            wanted = [index + offset for index in indices]
            for index, (file_index, frame) in zip(
                indices, _frames_at(cap, path, wanted, total), strict=True
            ):
                _check_size(frame, view.camera, path, file_index, where)
                yield index, frame
        finally:
            cap.release()

    def with_views(self, names: Sequence[str]) -> Clip:
        """This clip with the views named, in that order (``frame_count`` and ``notes``
        recomputed for them). ClipError for an unknown name, listing the views."""
        by_name = {view.name: view for view in self.views}
        views = tuple(by_name[n] for n in _chosen(names, list(by_name), self.sidecar_path))
        count, notes = _common_frames(views, self.sidecar_path)
        return replace(
            self,
            video_path=views[0].video_path,
            camera=views[0].camera,
            frame_count=count,
            views=views,
            notes=notes,
        )

    def sha256(self) -> dict:
        """SHA-256 hex digests of the first view's video and of the sidecar, read in 1 MiB
        blocks; with several views, also ``"views"``: each view's name -> its video's; when a
        view has a background file, also ``"backgrounds"``: each such view's name -> the
        background's (the foreground cue reads it, so a replay must see the same one)."""
        digests: dict = {
            "video": file_sha256(self.video_path),
            "sidecar": file_sha256(self.sidecar_path),
        }
        if len(self.views) > 1:
            digests["views"] = {
                view.name: digests["video"] if i == 0 else file_sha256(view.video_path)
                for i, view in enumerate(self.views)
            }
        backgrounds = {
            view.name: file_sha256(view.background_path)
            for view in self.views
            if view.background_path is not None
        }
        if backgrounds:
            digests["backgrounds"] = backgrounds
        return digests


def _together(streams: list) -> Iterator[tuple[int, tuple[np.ndarray, ...]]]:
    """One ``(index, images)`` per frame from one ``(index, image)`` stream per view."""
    try:
        for stream in streams:
            start = getattr(stream, "start", None)
            if start is not None:
                start()  # every view's thread decodes from the first frame on
        for items in zip(*streams, strict=False):
            yield items[0][0], tuple(image for _, image in items)
    finally:
        for stream in streams:
            stream.close()


def file_sha256(path: Path) -> str:
    """The SHA-256 hex digest of a file, read in blocks; ClipError naming an unreadable one."""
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


def _beside(sidecar: Path, name: str) -> Path:
    path = Path(name)
    return path if path.is_absolute() else sidecar.parent / path


def _open_view(
    spec: ViewSpec,
    video_path: Path,
    sidecar: Path,
    parsed: Sidecar,
    override: Camera | Path | None,
) -> tuple[View, float]:
    """Open one view's video: frame 0 decodes at its camera's size (a ``.cal`` camera takes
    the size from it), its frames are counted, and its frame-0 joints are in front of a
    camera read here. Returns the view and the video's own frame rate (0 when unknown)."""
    try:
        cap = _open_video(video_path)
    except ClipError as exc:
        if not spec.location:
            raise
        raise _fail(exc.path, f"{exc.reason} (view {spec.name} in {sidecar.name})") from None
    try:
        ok, frame = cap.read()
        if not ok or frame is None:
            raise _fail(video_path, "the video has no frames, or its first frame cannot be decoded")
        frame = _as_bgr(frame, video_path, 0)
        size = (frame.shape[1], frame.shape[0])
        cal: Path | None = None
        if isinstance(override, Camera):
            camera = override
            _check_size(frame, camera, video_path, 0, "the image_size of the camera given")
            words = ("the camera given", "its R and t")
        else:
            if override is not None:
                cal = override
            elif not isinstance(spec.camera, Camera):
                cal = _beside(sidecar, spec.camera)
                if not cal.exists():
                    raise _fail(
                        cal, f"camera file not found ({spec.camera_location} in {sidecar.name})"
                    )
            if cal is not None:
                camera = read_cal(cal, size)
                words = _camera_words(spec, cal)
            else:
                camera = spec.camera
                where = f"{spec.camera_location}.image_size in {sidecar.name}"
                _check_size(frame, camera, video_path, 0, where)
                words = None  # checked with the sidecar
        fps = cap.get(cv2.CAP_PROP_FPS)
        frame_count = _count_frames(cap, video_path)
    finally:
        cap.release()
    if words is not None:
        _Validator(sidecar).in_front(parsed.ground_truth, camera, parsed.skeleton, *words)
    background = None
    if spec.background is not None:
        background = _beside(sidecar, spec.background)
        where = f"{spec.background_location} in {sidecar.name}"
        check_background(background, camera.image_size, where)
    view = View(spec.name, video_path, camera, spec.frame_offset, frame_count, background, cal)
    return view, fps if math.isfinite(fps) and fps > 0 else 0.0


def _check_rates(views: list[View], rates: list[float], sidecar: Path, fps: float) -> None:
    """Every view's video at one frame rate (those that say theirs): the sidecar's ``fps``
    is the clip's, as for one video, but clip frame i must be the same instant in every view."""
    known = [(view, rate) for view, rate in zip(views, rates, strict=True) if rate > 0]
    if all(math.isclose(rate, known[0][1], rel_tol=_SAME_RATE) for _, rate in known):
        return
    listed = ", ".join(f"{view.name} ({view.video_path.name}) {rate:g} fps" for view, rate in known)
    raise _fail(
        sidecar,
        f"the views' videos have different frame rates: {listed}; clip frame i must be the "
        f"same instant in every view, so convert them to one rate (the sidecar's fps is "
        f"{fps:g})",
    )


#: Relative difference below which two videos' frame rates are the same.
_SAME_RATE = 1e-4


def load_clip(
    video: str | os.PathLike | None,
    sidecar: str | os.PathLike | None = None,
    *,
    views: Sequence[str] | None = None,
    camera: str | os.PathLike | Camera | None = None,
    keep_first_frames: bool = False,
    joint_map: str | os.PathLike | dict | None = None,
) -> Clip:
    """Load and check a clip bundle.

    ``video`` is the video file (its sidecar defaults to the same path with suffix
    ``.json``), or the sidecar itself when it ends in ``.json``, or None to take the video
    from the sidecar's "video" key (relative to the sidecar's folder; without the key, the
    one ``<stem>.avi``/``.mp4``/... beside the sidecar). An explicit ``video`` wins over
    the key. A ``jcmm-clip/2`` sidecar names every view's video: give it alone.

    ``views`` keeps the views named, in that order (only their videos are opened);
    ``camera`` (the path of a ``.cal`` file, or a :class:`Camera`) replaces the camera of a
    one-view clip (after ``views``).

    Checks the sidecar (see :func:`parse_sidecar`), that every video opens, that its first
    frame decodes at its camera's ``image_size``, that the videos share one frame rate, that
    every view has clip frame 0, and that the ground truth is not longer than the clip.
    Raises :class:`ClipError` for any problem.

    A HumanEva-I trial video without a sidecar (``S2/Image_Data/Gestures_1_(C1).avi``), or
    one given with its ``.c3d`` as the sidecar, is read in place by
    :func:`jcmm_viz.humaneva.load_trial` (``views`` are then camera names; only there do
    ``keep_first_frames`` and ``joint_map`` apply). See docs/humaneva.md.
    """
    video_path = None if video is None else Path(os.fspath(video))
    sidecar_path = None if sidecar is None else Path(os.fspath(sidecar))
    if video_path is not None and video_path.suffix.lower() == ".json":
        if sidecar_path is not None:
            raise _fail(video_path, "expected a video, got a .json file (the sidecar is given too)")
        video_path, sidecar_path = None, video_path

    # HumanEva-I read in place: jcmm_viz/humaneva.py reads the trial's camera, sync and
    # motion capture from its tree and builds the Clip. Imported here (it imports this module).
    from jcmm_viz import humaneva

    if humaneva.is_trial(video_path, sidecar_path):
        return humaneva.load_trial(
            video_path,
            sidecar_path,
            views=views,
            camera=camera,
            keep_first_frames=keep_first_frames,
            joint_map=joint_map,
        )
    if keep_first_frames or joint_map is not None:
        raise _fail(
            video_path if video_path is not None else sidecar_path,
            "keep_first_frames and joint_map (--keep-first-frames, --joint-map) apply only to "
            "a HumanEva-I trial read in place (a video in S<n>/Image_Data without a sidecar)",
        )
    if sidecar_path is None:
        if video_path is None:
            raise ValueError("load_clip needs a video or a sidecar path")
        sidecar_path = video_path.with_suffix(".json")
        if not sidecar_path.exists() and not video_path.exists():
            raise _fail(video_path, "video not found (and no sidecar beside it either)")
        if not sidecar_path.exists():
            raise _fail(
                sidecar_path,
                f"sidecar not found: {video_path.name} needs a JSON sidecar with the same "
                f"stem ({sidecar_path.name}) or one named explicitly",
            )
    override = None
    if camera is not None:
        override = camera if isinstance(camera, Camera) else Path(os.fspath(camera))
        if isinstance(override, Path) and override.suffix.lower() != ".cal":
            raise _fail(override, "expected a .cal camera file")

    parsed = _read_sidecar(sidecar_path, frame_zero=override is None)
    if video_path is not None and parsed.schema == SCHEMA_2:
        raise _fail(
            sidecar_path,
            f"a {SCHEMA_2} sidecar names the video of every view; give the sidecar alone, "
            f"without {video_path.name}",
        )
    specs = parsed.views
    if views is not None:
        by_name = {spec.name: spec for spec in specs}
        specs = tuple(by_name[n] for n in _chosen(views, list(by_name), sidecar_path))
    if override is not None and len(specs) != 1:
        raise _fail(
            sidecar_path,
            f"a camera given for the clip replaces the camera of a one-view clip, but this "
            f"one has {len(specs)} views ({', '.join(s.name for s in specs)}); choose one "
            f"(--views)",
        )

    loaded, rates = [], []
    for spec in specs:
        path = video_path if video_path is not None else _find_video(sidecar_path, spec.video)
        view, rate = _open_view(spec, path, sidecar_path, parsed, override)
        loaded.append(view)
        rates.append(rate)
    _check_rates(loaded, rates, sidecar_path, parsed.fps)
    for spec, view in zip(specs, loaded, strict=True):
        if view.frame_offset >= view.frame_count:
            raise _fail(
                sidecar_path,
                f"{spec.location}.frame_offset is {view.frame_offset}, but view {view.name}'s "
                f"video {view.video_path.name} has {view.frame_count} frames "
                f"(0..{view.frame_count - 1}): no clip frame is in every view",
            )
    all_views = tuple(loaded)
    frame_count, notes = _common_frames(all_views, sidecar_path)

    gt_frames = len(parsed.ground_truth)
    if gt_frames > frame_count:
        first = all_views[0]
        if len(all_views) == 1 and not first.frame_offset:
            has = f"the video {first.video_path.name} has {frame_count}"
            index = "video frame i"
        else:
            has = f"the clip has {frame_count} (the frames all its views have)"
            index = "clip frame i"
        raise _fail(
            sidecar_path,
            f"ground_truth has {gt_frames} frames but {has}; ground_truth[i] is {index}, so "
            f"it cannot be longer",
        )
    return Clip(
        sidecar_path=sidecar_path,
        video_path=all_views[0].video_path,
        fps=parsed.fps,
        camera=all_views[0].camera,
        skeleton=parsed.skeleton,
        ground_truth=parsed.ground_truth,
        frame_count=frame_count,
        views=all_views,
        notes=notes,
    )


# --------------------------------------------------------------------------------------------
# Frame ranges

#: Frame numbers longer than this are past any video (and Python's int conversion limit).
_MAX_FRAME_DIGITS = 30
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
    longest = max(len(a.lstrip("-")), len(b.lstrip("-")))
    if longest > _MAX_FRAME_DIGITS:
        raise ValueError(
            f"frame range {_short(text.strip(), 40)!r} has a frame number of {longest} digits, "
            f"past the end of any video"
        )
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
