"""HumanEva-I trials read in place: a trial's video, camera, sync and motion capture as the
dataset ships them, without a sidecar.

A trial video ``S2/Image_Data/Gestures_1_(C1).avi`` with no ``Gestures_1_(C1).json`` beside
it is read with the files of its subject's folder (see docs/humaneva.md)::

    S2/Calibration_Data/C1.cal              the camera (some copies spell it Calibration_DATA)
    S2/Sync_Data/Gestures_1_(C1).ofs        IM_ST MC_ST MC_SC: video frame -> mocap frame
    S2/Mocap_Data/Gestures_1.c3d            the ground truth: the C3D points RCLO, RHUO, RRAO
    S2/Background/Background_1_(C1).avi     the empty scene, when there (or Background/ beside S2)

With 1-based indices, mocap frame ``MC_ST + (image frame - IM_ST) * MC_SC``; video frame
``v`` (0-based) of the file is image frame ``v + 1``. A fractional mocap frame is
interpolated linearly between its two neighbours, ``a + (b - a) * f``; a joint one of them
lacks is unknown (NaN). The first :data:`SKIPPED_FRAMES` video frames are skipped (the
dataset's XVID bug) unless ``keep_first_frames``; clip frame 0 is the first kept frame with
complete ground truth, realised as each view's ``frame_offset``.

:func:`load_trial` builds the :class:`~jcmm_viz.clip.Clip` (``sidecar_path`` is the
``.c3d``, what the ground truth comes from); :func:`jcmm_viz.clip.load_clip` calls it for a
path :func:`is_trial` recognises. Every problem is a :class:`~jcmm_viz.errors.ClipError`
naming the file.
"""

from __future__ import annotations

import difflib
import io
import json
import math
import os
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jcmm_viz.camera import MIN_DEPTH_MM, Camera
from jcmm_viz.errors import ClipError
from jcmm_viz.skeleton import Skeleton

__all__ = [
    "DEFAULT_JOINT_MAP",
    "JOINTS",
    "PARENTS",
    "SKIPPED_FRAMES",
    "Mocap",
    "Sync",
    "Trial",
    "interpolate",
    "is_trial",
    "joint_positions",
    "load_trial",
    "parse_trial_path",
    "read_c3d",
    "read_joint_map",
    "read_ofs",
]

#: The joints tracked, and their parents (the right arm, as every clip here).
JOINTS = ("right_shoulder", "right_elbow", "right_wrist")
PARENTS = (None, "right_shoulder", "right_elbow")

#: The C3D points that are the right arm's joints: the HumanEva toolkit's joint centres
#: (TOOLBOX_common/define_markers.m: JOINT_CENTER_RIGHT_SHOULDER/ELBOW/WRIST), also the
#: origins of the clavicle, upper arm and lower arm segments.
DEFAULT_JOINT_MAP: dict[str, tuple[str, ...]] = {
    "right_shoulder": ("RCLO",),
    "right_elbow": ("RHUO",),
    "right_wrist": ("RRAO",),
}

#: Video frames skipped at the start of every HumanEva-I video: the dataset's README says
#: the first 5 are bad (an XVID encoding bug) and its sequences start at frame 6 (1-based).
SKIPPED_FRAMES = 5

#: The folders of a subject as usually spelt; they are found whatever their capitals.
_FOLDER_NAMES = {
    "calibration": "Calibration_Data",
    "sync": "Sync_Data",
    "mocap": "Mocap_Data",
}
_FOLDERS = {kind: name.lower() for kind, name in _FOLDER_NAMES.items()}
_IMAGE_FOLDER = "image_data"
#: The folder of the background videos: in the subject's folder, or beside it (at the top of
#: the dataset, where some copies keep the one set every subject shares).
_BACKGROUND_FOLDER = "background"
#: ``<Action>_<Trial>_(<Camera>)``: ``Walking_1_(C1)``, ``ThrowCatch_2_(BW3)``.
_TRIAL_NAME = re.compile(r"^(?P<action>[A-Za-z]\w*?)_(?P<trial>\d+)_\((?P<camera>[A-Za-z0-9]+)\)$")
#: How far MC_SC may differ between the views' .ofs files (relative).
_SAME_SCALE = 1e-9
#: A view this many frames (or more) out of step with the first is noted.
_STEP_TOLERANCE = 1e-3
#: C3D point units -> mm.
_UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "": 1.0}


def _fail(path: Path | str, message: str) -> ClipError:
    return ClipError(path, " ".join(str(message).split()))


# --------------------------------------------------------------------------------------------
# The trial's files


@dataclass(frozen=True)
class Trial:
    """A trial's place in a HumanEva-I tree, from the path of one of its videos."""

    video: Path  # the video named
    subject: Path  # S1, S2, ...: the folder holding Image_Data, Calibration_Data, ...
    action: str  # Walking, Gestures, ...
    trial: str  # "1", "2", "3"
    camera: str  # the video's camera: C1, C2, C3, BW1, ...

    @property
    def stem(self) -> str:
        return f"{self.action}_{self.trial}"

    @property
    def label(self) -> str:
        return f"{self.subject.name} {self.action} {self.trial}"

    def video_of(self, camera: str) -> Path:
        return self.video.parent / f"{self.stem}_({camera}).avi"

    def folder(self, kind: str) -> Path:
        """The subject's folder of ``kind`` (``calibration``, ``sync``, ``mocap``), whatever
        its capitals (``Calibration_Data``, ``Calibration_DATA``); the usual spelling when
        there is none."""
        wanted = _FOLDERS[kind]
        try:
            found = sorted(
                p for p in self.subject.iterdir() if p.is_dir() and p.name.lower() == wanted
            )
        except OSError:
            found = []
        return found[0] if found else self.subject / _FOLDER_NAMES[kind]

    def cal_of(self, camera: str) -> Path:
        return self.folder("calibration") / f"{camera}.cal"

    def ofs_of(self, camera: str) -> Path:
        return self.folder("sync") / f"{self.stem}_({camera}).ofs"

    @property
    def c3d(self) -> Path:
        return self.folder("mocap") / f"{self.stem}.c3d"

    def background_of(self, camera: str) -> Path | None:
        """The background video of ``camera`` (the empty scene), or None:
        ``Background_<n>_(<camera>).avi`` (the lowest ``n``) in the subject's ``Background``
        folder, else in a ``Background`` folder beside the subject's, whatever the capitals."""
        pattern = re.compile(
            r"^background_(\d+)_\(" + re.escape(camera.lower()) + r"\)\.avi$", re.IGNORECASE
        )
        for parent in (self.subject, self.subject.parent):
            try:
                folders = sorted(
                    p
                    for p in parent.iterdir()
                    if p.is_dir() and p.name.lower() == _BACKGROUND_FOLDER
                )
                found = sorted(
                    (int(m.group(1)), p.name, p)
                    for folder in folders
                    for p in folder.iterdir()
                    if (m := pattern.match(p.name)) and p.is_file()
                )
            except OSError:
                continue
            if found:
                return found[0][2]
        return None

    def cameras(self) -> list[str]:
        """The cameras whose video of this trial is in Image_Data."""
        pattern = re.compile(re.escape(self.stem) + r"_\(([A-Za-z0-9]+)\)\.avi$", re.IGNORECASE)
        try:
            names = [
                m.group(1) for p in self.video.parent.iterdir() if (m := pattern.match(p.name))
            ]
        except OSError:
            names = []
        return sorted(names)


def parse_trial_path(video: str | os.PathLike) -> Trial | None:
    """The :class:`Trial` of a video path ``.../S2/Image_Data/Gestures_1_(C1).avi``, or None
    when the path does not have that shape (a folder ``Image_Data``, whatever its capitals,
    and the name ``<Action>_<n>_(<Camera>).avi``)."""
    path = Path(os.fspath(video))
    if path.suffix.lower() != ".avi" or path.parent.name.lower() != _IMAGE_FOLDER:
        return None
    match = _TRIAL_NAME.match(path.stem)
    if match is None:
        return None
    return Trial(path, path.parent.parent, match["action"], match["trial"], match["camera"])


def is_trial(video: Path | None, sidecar: Path | None) -> bool:
    """Whether :func:`~jcmm_viz.clip.load_clip` should read ``video`` as a HumanEva-I trial:
    a ``.c3d`` given as its sidecar, or no sidecar at all, none beside the video, and a
    trial video's path (:func:`parse_trial_path`)."""
    if sidecar is not None:
        return sidecar.suffix.lower() == ".c3d" and video is not None
    if video is None or video.with_suffix(".json").exists():
        return False
    return parse_trial_path(video) is not None


# --------------------------------------------------------------------------------------------
# .ofs: the sync of a video with the motion capture


@dataclass(frozen=True)
class Sync:
    """An ``.ofs`` file: ``mocap = mc_st + (image - im_st) * mc_sc``, 1-based indices."""

    im_st: float
    mc_st: float
    mc_sc: float
    path: Path | None = None

    def mocap_index(self, video_frame):
        """The 1-based (fractional) mocap frame of the file's 0-based ``video_frame`` (a
        number or an array): video frame v is image frame v + 1."""
        return (
            self.mc_st + (np.asarray(video_frame, dtype=np.float64) + 1.0 - self.im_st) * self.mc_sc
        )

    def __str__(self) -> str:
        return f"im_st {self.im_st:g}, mc_st {self.mc_st:g}, mc_sc {self.mc_sc:g}"


def read_ofs(path: str | os.PathLike) -> Sync:
    """Read a HumanEva-I ``.ofs`` sync file: three numbers ``IM_ST MC_ST MC_SC`` (the toolkit's
    ReadStreamOffset.m). ClipError naming the file unless it is exactly three finite numbers
    with ``MC_SC > 0``."""
    path = Path(path)
    if not path.is_file():
        raise _fail(path, "sync file not found" if not path.exists() else "sync file is not a file")
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise _fail(path, f"cannot read the sync file as text ({exc})") from None
    tokens = text.split()
    layout = "three numbers IM_ST MC_ST MC_SC (mocap frame = MC_ST + (image frame - IM_ST) * MC_SC)"
    if len(tokens) != 3:
        raise _fail(path, f"a .ofs sync file holds {layout}, but this one has {len(tokens)} values")
    values = []
    for name, token in zip(("IM_ST", "MC_ST", "MC_SC"), tokens, strict=True):
        try:
            value = float(token)
        except ValueError:
            raise _fail(
                path, f"{name} is {token[:30]!r}, not a number; a .ofs holds {layout}"
            ) from None
        if not math.isfinite(value):
            raise _fail(path, f"{name} is {token[:30]}; every number must be finite")
        values.append(value)
    if values[2] <= 0:
        raise _fail(
            path,
            f"MC_SC is {values[2]:g}, but it is the mocap frames per video frame (about 2 for "
            f"120 Hz mocap and 60 Hz video) and must be > 0",
        )
    return Sync(*values, path=path)


# --------------------------------------------------------------------------------------------
# C3D motion capture


@dataclass(frozen=True, eq=False)
class Mocap:
    """A C3D file's points: ``points`` ``(frames, labels, 3)`` float64 mm, NaN where the
    point is missing (its residual negative, or all three coordinates exactly 0, as the
    toolkit takes a zero marker); ``labels`` stripped of their padding; ``rate`` in Hz.
    Index 0 is the file's first frame: the toolkit's (and the ``.ofs``'s) mocap frame 1."""

    path: Path
    labels: tuple[str, ...]
    rate: float
    points: np.ndarray

    @property
    def frame_count(self) -> int:
        return int(self.points.shape[0])


def read_c3d(path: str | os.PathLike) -> Mocap:
    """Read a C3D file's 3D points with the ``c3d`` package (units converted to mm)."""
    import c3d  # the maintained pure-Python reader; imported here, with the first C3D

    path = Path(path)
    if not path.is_file():
        raise _fail(path, "motion capture not found" if not path.exists() else "not a file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise _fail(path, f"cannot read the motion capture: {exc.strerror or exc}") from None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            reader = c3d.Reader(io.BytesIO(raw))
            labels = tuple(str(label).strip() for label in reader.point_labels)
            rate = float(reader.point_rate)
            units_param = reader.get("POINT:UNITS")
            units = units_param.string_value.strip().lower() if units_param is not None else ""
            frames = [points[:, :4].astype(np.float64) for _, points, _ in reader.read_frames()]
        except Exception as exc:  # the reader raises many kinds for a file that is not C3D
            raise _fail(path, f"cannot read as a C3D file ({type(exc).__name__}: {exc})") from None
    ends = [w for w in caught if "end of file" in str(w.message).lower()]
    if ends:
        raise _fail(path, "the C3D file ends before its last frame (truncated?)")
    if not frames:
        raise _fail(path, "the C3D file has no frames")
    if units not in _UNITS:
        raise _fail(path, f"POINT:UNITS is {units!r}; expected mm (or cm, m)")
    data = np.stack(frames)
    if data.shape[1] != len(labels):
        raise _fail(path, f"the C3D file has {data.shape[1]} points but {len(labels)} labels")
    points = data[..., :3] * _UNITS[units]
    missing = (data[..., 3] < 0) | np.all(data[..., :3] == 0.0, axis=-1)
    points[missing] = np.nan
    points.setflags(write=False)
    if not (math.isfinite(rate) and rate > 0):
        raise _fail(path, f"the C3D point rate is {rate:g} Hz; it must be > 0")
    return Mocap(path, labels, rate, points)


# --------------------------------------------------------------------------------------------
# The joints: which C3D points they are


def read_joint_map(path: str | os.PathLike) -> dict[str, tuple[str, ...]]:
    """A joint mapping file: a JSON object ``{joint: "LABEL" or ["LABEL", ...]}`` naming for
    some of :data:`JOINTS` the C3D point (or the points whose mean) it is; the joints it
    leaves out keep :data:`DEFAULT_JOINT_MAP`. Returns the whole mapping."""
    path = Path(path)
    try:
        data = json.loads(path.read_bytes().decode("utf-8-sig"))
    except FileNotFoundError:
        raise _fail(path, "joint mapping file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise _fail(path, f"cannot read the joint mapping ({exc})") from None
    except json.JSONDecodeError as exc:
        raise _fail(
            path, f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}"
        ) from None
    return parse_joint_map(data, path)


def parse_joint_map(data, path: str | os.PathLike = "joint map") -> dict[str, tuple[str, ...]]:
    """:func:`read_joint_map` of decoded JSON (``path`` names it in errors)."""
    shape = 'a JSON object {"right_wrist": "RRAO", "right_elbow": ["RELB", "RHUO"], ...}'
    if not isinstance(data, dict):
        raise _fail(path, f"a joint mapping must be {shape}")
    mapping = dict(DEFAULT_JOINT_MAP)
    for joint, value in data.items():
        if joint not in mapping:
            close = difflib.get_close_matches(joint, JOINTS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise _fail(path, f"unknown joint {joint!r}{hint}; the joints are {', '.join(JOINTS)}")
        labels = [value] if isinstance(value, str) else value
        if (
            not isinstance(labels, list)
            or not labels
            or not all(isinstance(label, str) and label.strip() for label in labels)
        ):
            raise _fail(
                path,
                f"{joint} must be a C3D point label or a non-empty list of labels (averaged), "
                f"got {json.dumps(value)[:60]}",
            )
        mapping[joint] = tuple(label.strip() for label in labels)
    return mapping


def joint_positions(
    mocap: Mocap, joint_map: Mapping[str, Sequence[str]], source: str = ""
) -> np.ndarray:
    """``(frames, len(JOINTS), 3)`` mm: each joint the mean of its mapped points (NaN at a
    frame where any of them is missing). ClipError naming the C3D file and the label for a
    point it does not have (``source`` says where the mapping came from)."""
    index = {}
    for i, label in enumerate(mocap.labels):
        index.setdefault(label, i)
    out = np.empty((mocap.frame_count, len(JOINTS), 3))
    for j, joint in enumerate(JOINTS):
        columns = []
        for label in joint_map[joint]:
            if label not in index:
                close = difflib.get_close_matches(label, mocap.labels, n=3, cutoff=0.6)
                hint = f" (close: {', '.join(close)})" if close else ""
                raise _fail(
                    mocap.path,
                    f"no point {label!r} ({joint}, {source or 'the mapping given'}) among the "
                    f"C3D's {len(mocap.labels)} point labels{hint}; map the joint to another "
                    f"point with --joint-map FILE.json",
                )
            columns.append(index[label])
        out[:, j] = mocap.points[:, columns].mean(axis=1)
    return out


def interpolate(positions: np.ndarray, mocap_index) -> np.ndarray:
    """``positions`` ``(M, K, 3)`` (mocap frames 1..M) at the 1-based, fractional
    ``mocap_index`` (``(F,)``) -> ``(F, K, 3)``: at a whole index that frame; between, ``a +
    (b - a) * f`` of the frames either side (``f`` the fraction); NaN outside 1..M and where
    a frame needed lacks the joint."""
    m = np.atleast_1d(np.asarray(mocap_index, dtype=np.float64))
    count = positions.shape[0]
    out = np.full((m.size,) + positions.shape[1:], np.nan)
    low = np.floor(m)
    frac = m - low
    whole = (frac == 0) & (low >= 1) & (low <= count)
    out[whole] = positions[low[whole].astype(np.intp) - 1]
    between = (frac > 0) & (low >= 1) & (low + 1 <= count)
    a = positions[low[between].astype(np.intp) - 1]
    b = positions[low[between].astype(np.intp)]
    out[between] = a + (b - a) * frac[between][:, None, None]
    return out


# --------------------------------------------------------------------------------------------
# The clip


def _complete(gt: np.ndarray) -> np.ndarray:
    return np.all(np.isfinite(gt), axis=(1, 2))


@dataclass(frozen=True, eq=False)
class _Opened:
    """One view as read: its video (its own frame rate, 0 when unknown, and frame count),
    camera (``cal`` None for a Camera given) and sync."""

    name: str
    video: Path
    camera: Camera
    cal: Path | None
    sync: Sync
    fps: float
    frame_count: int
    background: Path | None = None


def load_trial(
    video: str | os.PathLike,
    c3d: str | os.PathLike | None = None,
    *,
    views: Sequence[str] | None = None,
    camera: str | os.PathLike | Camera | None = None,
    keep_first_frames: bool = False,
    joint_map: str | os.PathLike | Mapping[str, Sequence[str]] | None = None,
):
    """Read the HumanEva-I trial of ``video`` (``.../S2/Image_Data/Gestures_1_(C1).avi``) in
    place -> :class:`~jcmm_viz.clip.Clip`.

    ``c3d`` is the motion capture (default ``S2/Mocap_Data/Gestures_1.c3d``); ``views`` the
    cameras to use, in order (default: the video's own), each its ``<trial>_(<camera>).avi``,
    ``<camera>.cal`` and ``<trial>_(<camera>).ofs``; ``camera`` replaces the camera of a
    one-view clip; ``keep_first_frames`` keeps the first :data:`SKIPPED_FRAMES` video frames;
    ``joint_map`` (a JSON file, see :func:`read_joint_map`, or a mapping) names the C3D
    points of the joints. A view's background video (:meth:`Trial.background_of`), when
    there, is its ``background_path``: the foreground cue's background. The clip's
    ``notes`` say which file was used for what.
    """
    from jcmm_viz import clip as clips  # here: clip.py calls this module from load_clip

    video = Path(os.fspath(video))
    trial = parse_trial_path(video)
    if trial is None:
        raise _fail(
            video,
            "not a HumanEva-I trial video: expected S<n>/Image_Data/<Action>_<trial>_(<camera>).avi, "
            "e.g. S2/Image_Data/Gestures_1_(C1).avi (or give a JSON sidecar)",
        )
    names = [trial.camera] if views is None else list(views)
    if isinstance(views, str):
        names = [views]
    if not names:
        raise _fail(video, "no views chosen")
    repeated = [n for i, n in enumerate(names) if n in names[:i]]
    if repeated:
        raise _fail(video, f"view {repeated[0]!r} is chosen twice")
    override = None
    if camera is not None:
        override = camera if isinstance(camera, Camera) else Path(os.fspath(camera))
        if isinstance(override, Path) and override.suffix.lower() != ".cal":
            raise _fail(override, "expected a .cal camera file")
        if len(names) != 1:
            raise _fail(
                video,
                f"a camera given for the clip replaces the camera of a one-view clip, but this "
                f"one has {len(names)} views ({', '.join(names)}); choose one (--views)",
            )
    notes: list[str] = []

    def used(path: Path, what: str) -> None:
        notes.append(f"HumanEva-I in place: {path} ({what})")

    # Each view: its video (frame 0 decodes; its size is the camera's), camera and sync.
    opened = []
    for name in names:
        path = trial.video_of(name)
        if not path.exists():
            have = trial.cameras()
            listed = f"; the trial's videos are {', '.join(have)}" if have else ""
            raise _fail(
                path, f"video not found (view {name} of the HumanEva-I trial {trial.label}){listed}"
            )
        cap = clips._open_video(path)
        try:
            ok, frame = cap.read()
            if not ok or frame is None:
                raise _fail(path, "the video has no frames, or its first frame cannot be decoded")
            frame = clips._as_bgr(frame, path, 0)
            size = (frame.shape[1], frame.shape[0])
            fps = cap.get(clips.cv2.CAP_PROP_FPS)
            frame_count = clips._count_frames(cap, path)
        finally:
            cap.release()
        if isinstance(override, Camera):
            cam = override
            clips._check_size(frame, cam, path, 0, "the image_size of the camera given")
            used_cal = None
        else:
            used_cal = override if override is not None else trial.cal_of(name)
            if not used_cal.exists():
                raise _fail(used_cal, f"camera file not found (the calibration of view {name})")
            cam = clips.read_cal(used_cal, size)
        sync = read_ofs(trial.ofs_of(name))
        background = trial.background_of(name)
        if background is not None:
            clips.check_background(background, size, f"the background video of view {name}")
        fps = fps if math.isfinite(fps) and fps > 0 else 0.0
        opened.append(_Opened(name, path, cam, used_cal, sync, fps, frame_count, background))

    # The motion capture and the joints.
    c3d_path = trial.c3d if c3d is None else Path(os.fspath(c3d))
    mocap = read_c3d(c3d_path)
    if joint_map is None:
        mapping, source = DEFAULT_JOINT_MAP, "HumanEva-I's joint centre"
    elif isinstance(joint_map, Mapping):
        mapping, source = parse_joint_map(dict(joint_map)), "the mapping given"
    else:
        mapping, source = read_joint_map(joint_map), f"from {Path(joint_map).name}"
    positions = joint_positions(mocap, mapping, source)
    skip = 0 if keep_first_frames else SKIPPED_FRAMES
    for view in opened:
        last = view.frame_count - 1
        m_lo, m_hi = view.sync.mocap_index([skip, last])
        if m_hi < 1 or m_lo > mocap.frame_count:
            raise _fail(
                view.sync.path,
                f"puts video frames {skip}..{last} of {view.video.name} at mocap frames "
                f"{m_lo:g}..{m_hi:g} ({view.sync}), but {c3d_path.name} has frames "
                f"1..{mocap.frame_count}: a wrong .ofs (or another trial's)",
            )

    # Sync: clip frame i is video frame offset_c + i of every view c, the same instant.
    first_sync, first_path = opened[0].sync, opened[0].video
    steps = [0]
    for view in opened[1:]:
        name, sync = view.name, view.sync
        if not math.isclose(sync.mc_sc, first_sync.mc_sc, rel_tol=_SAME_SCALE):
            raise _fail(
                sync.path,
                f"MC_SC is {sync.mc_sc:g}, but {first_sync.path.name} (view {names[0]}) has "
                f"{first_sync.mc_sc:g}: the views' videos would drift apart; every view of a "
                f"clip must run at one rate",
            )
        # view c's frame v shows the instant of the first view's frame v - step
        step = float(first_sync.mocap_index(0) - sync.mocap_index(0)) / first_sync.mc_sc
        whole = round(step)
        if abs(step - whole) >= _STEP_TOLERANCE:
            gap = abs(step - whole)
            ms = f", {1000 * gap / opened[0].fps:.1f} ms" if opened[0].fps else ""
            notes.append(
                f"{sync.path}: view {name}'s frames fall between the first view's "
                f"({gap:.3f} frames{ms} apart): clip frames are matched to the nearest"
            )
        steps.append(int(whole))
    low = max(skip - step for step in steps)
    high = min(view.frame_count - 1 - step for view, step in zip(opened, steps, strict=True))
    if high < low:
        far = max(range(len(steps)), key=lambda c: abs(steps[c]))
        raise _fail(
            opened[far].sync.path,
            f"puts view {names[far]} {steps[far]} frames from view {names[0]}: the views' "
            f"videos share no frame from frame {skip} on (a wrong .ofs, or another trial's?)",
        )
    candidates = np.arange(low, high + 1)
    gt_all = interpolate(positions, first_sync.mocap_index(candidates))
    complete = np.flatnonzero(_complete(gt_all))
    if complete.size == 0:
        lacking = [JOINTS[j] for j in range(len(JOINTS)) if not np.isfinite(gt_all[:, j]).all()]
        raise _fail(
            c3d_path,
            f"no video frame {low}..{high} of {first_path.name} has every joint: "
            f"{', '.join(lacking)} ({', '.join('/'.join(mapping[j]) for j in lacking)}) missing "
            f"at the mocap frames they sync to",
        )
    start = int(candidates[complete[0]])
    offsets = [start + step for step in steps]
    frame_count = min(view.frame_count - off for view, off in zip(opened, offsets, strict=True))
    gt = gt_all[complete[0] : complete[0] + frame_count]
    known = np.flatnonzero(np.any(np.isfinite(gt), axis=(1, 2)))
    gt = np.ascontiguousarray(gt[: int(known[-1]) + 1])
    gt.setflags(write=False)

    # Frame 0 as the tracker needs it: in front of every camera, bones of a length.
    skeleton = Skeleton.from_names(JOINTS, PARENTS)
    for view in opened:
        behind = np.flatnonzero(~view.camera.in_front(gt[0]))
        if behind.size:
            j = int(behind[0])
            depth = view.camera.world_to_camera(gt[0, j])[2]
            where = view.cal if view.cal is not None else "the camera given"
            raise _fail(
                c3d_path,
                f"at clip frame 0 (video frame {start} of {first_path.name}) {JOINTS[j]} is "
                f"{depth:.6g} mm deep in view {view.name}'s camera ({where}), but it must be at least "
                f"{MIN_DEPTH_MM:g} mm in front of it: check the .cal (and that it is this "
                f"subject's)",
            )
    try:
        skeleton.check_bones(gt[0])
    except ValueError as exc:
        raise _fail(c3d_path, f"at clip frame 0 (video frame {start}): {exc}") from None

    rates = [view.fps for view in opened if view.fps]
    if any(not math.isclose(r, rates[0], rel_tol=1e-4) for r in rates):
        listed = ", ".join(f"{v.name} {v.fps:g} fps" for v in opened if v.fps)
        raise _fail(first_path, f"the views' videos have different frame rates: {listed}")
    fps = rates[0] if rates else mocap.rate / first_sync.mc_sc
    expected = mocap.rate / first_sync.mc_sc
    if not math.isclose(fps, expected, rel_tol=0.01):
        notes.append(
            f"{c3d_path}: {mocap.rate:g} Hz mocap at MC_SC {first_sync.mc_sc:g} is "
            f"{expected:g} video frames per second, but the video says {fps:g}"
        )

    # What was read, one line per file.
    kept = f"the first {skip} skipped (HumanEva-I's XVID bug; --keep-first-frames keeps them)"
    if keep_first_frames:
        kept = "the first frames kept"
    loaded = []
    for view, offset in zip(opened, offsets, strict=True):
        name = view.name
        used(
            view.video,
            f"view {name}, {view.frame_count} frames: clip frame 0 is video frame {offset}; {kept}",
        )
        if view.cal is not None:
            used(view.cal, f"camera of view {name}")
        used(view.sync.path, f"sync of view {name}: {view.sync}")
        if view.background is not None:
            used(view.background, f"background of view {name}: the median of its frames")
        loaded.append(
            clips.View(
                name, view.video, view.camera, offset, view.frame_count, view.background, view.cal
            )
        )
    described = ", ".join(f"{j} = {' + '.join(mapping[j])}" for j in JOINTS)
    map_file = () if joint_map is None or isinstance(joint_map, Mapping) else (Path(joint_map),)
    for path in map_file:
        used(path, "joint mapping")
    used(c3d_path, f"ground truth, {mocap.frame_count} frames at {mocap.rate:g} Hz: {described}")
    views_t = tuple(loaded)
    _, length_notes = clips._common_frames(views_t, c3d_path)
    return clips.Clip(
        sidecar_path=c3d_path,
        video_path=views_t[0].video_path,
        fps=float(fps),
        camera=views_t[0].camera,
        skeleton=skeleton,
        ground_truth=gt,
        frame_count=int(frame_count),
        views=views_t,
        notes=tuple(notes) + tuple(length_notes),
        sources=(*(view.sync.path for view in opened), *map_file),
    )
