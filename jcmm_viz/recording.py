"""Rerun recordings of a tracking run: the only module of jcmm-viz that writes with ``rerun``.

A :class:`Recorder` is a pipeline observer (``recorder(event, image)``): it logs each frame's
particles, constraint spheres, rectangles, estimate, ground truth, video frame and error
series as soon as the tracker produced them, so memory stays flat however long the clip.
:meth:`Recorder.finish` writes the summary (the Table-1-style metrics, the config, the
versions) and :meth:`Recorder.close` flushes the stream and moves the file into place.

A :class:`Recording` owns the ``rerun.RecordingStream`` and its sinks: a ``.rrd`` file that is
written under a temporary name beside the target and renamed when closed (so an existing
recording is never left half-overwritten), and optionally a live viewer (spawned or
connected). Several recorders can share one recording under different roots (``jcmm/``,
``spf/``) for ``--compare``. The entity layout is documented in docs/recording.md.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shlex
import shutil
import sys
import threading
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from jcmm_viz import __version__
from jcmm_viz.camera import Camera
from jcmm_viz.config import TrackerConfig
from jcmm_viz.cues import at_level, level_of, pyramid_scale
from jcmm_viz.errors import JcmmError
from jcmm_viz.events import FrameEvent
from jcmm_viz.likelihood import rect_corners
from jcmm_viz.lost import LostDetector, format_lost_markdown
from jcmm_viz.metrics import (
    LOST_THRESHOLD_MM,
    background_share_of_total,
    format_joint_table_markdown,
    format_value,
)
from jcmm_viz.outputs import (
    FIFO,
    MISSING,
    REGULAR,
    THROUGH,
    hold_fifo,
    move_into_place,
    real_target,
    release_fifo,
    remove_temp,
    reserve_temp,
    target_kind,
)
from jcmm_viz.rrd import (
    APPLICATION_ID,
    CLIP_PROPERTY,
    COMPONENTS_ARCHETYPE,
    ESTIMATE_ARCHETYPE,
    ESTIMATE_F64,
    HUMANEVA_SCHEMA,
    applied_property,
    path_part,
    result_property,
    tracker_property,
)

__all__ = [
    "APPLICATION_ID",
    "Recording",
    "Recorder",
    "RecordingError",
    "CameraView",
    "camera_views",
    "view_pixels",
    "make_blueprint",
    "summary_markdown",
    "versions",
    "RERUN_VERSION",
]

#: Where ``--spawn`` streams to: the viewer's default gRPC port on this machine.
DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"
RERUN_VERSION = rr.__version__
WRITE_FOOTER = True
#: The bytes an ``.rrd`` with its footer ends with, before a 4-byte version: a file without
#: them was cut short (its writer failed). Rerun 0.41's layout (tests/test_recording checks).
FOOTER_MAGIC = b"RRF2FOOT"
#: A folder with less free space than this when the file writer fails is called full.
_FULL_BYTES = 4 * 2**20
#: Room kept free beyond the next frames' estimate (the summary, the result, the footer).
ROOM_RESERVE = 4 * 2**20
#: Bytes a particle and frame costs at most, in 3D and in each view (docs/recording.md:
#: about 90 in 3D and one view together, plus 4 per component in each).
_PARTICLE_BYTES_3D = 80
_PARTICLE_BYTES_VIEW = 80
#: How long closing waits for a file writer whose last flush failed (it can hang).
_DEAD_WRITER_WAIT_S = 10.0
#: How long a flush at the end may take before the writer is taken for dead.
_FLUSH_TIMEOUT_S = 120.0

#: Class ids of the annotation context on ``world``.
CLASS_GROUND_TRUTH = 0
CLASS_ESTIMATE = 1
#: Estimate classes of the ``--compare`` roots (their own colours); other roots use 1.
ROOT_CLASSES = {"jcmm": 2, "spf": 3}
_CLASS_INFO = [
    (CLASS_GROUND_TRUTH, "ground truth", (40, 220, 40)),
    (CLASS_ESTIMATE, "estimate", (255, 150, 0)),
    (ROOT_CLASSES["jcmm"], "estimate JCMMPF", (255, 150, 0)),
    (ROOT_CLASSES["spf"], "estimate SPF", (255, 60, 60)),
]

#: One colour per joint (sphere, rectangles, series), cycled; apart from the estimate's
#: orange and the ground truth's green.
JOINT_COLOURS = np.array(
    [
        (140, 140, 255),
        (255, 90, 200),
        (0, 210, 255),
        (230, 230, 70),
        (190, 120, 255),
        (255, 170, 130),
    ],
    dtype=np.uint8,
)
#: Per-axis error series (hidden at first; click them in the legend); the 3D series takes
#: the joint's colour.
_AXIS_COLOURS = [(240, 110, 110), (110, 210, 110), (120, 150, 255)]
#: The tracks a root's image-motion step came from (``JointStep.image_motion``), in each view.
IMAGE_MOTION_COLOUR = (255, 210, 0)


def _weight_lut() -> np.ndarray:
    """(256, 4) RGBA from light (blue, translucent) to heavy (yellow, then red, opaque).

    Every colour stays bright enough to be seen on the viewer's dark background and on the
    video frame.
    """
    anchors = np.array(
        [(60, 110, 255), (0, 200, 230), (120, 230, 80), (255, 215, 0), (255, 60, 20)], dtype=float
    )
    x = np.linspace(0.0, 1.0, len(anchors))
    t = np.linspace(0.0, 1.0, 256)
    rgb = np.stack([np.interp(t, x, anchors[:, c]) for c in range(3)], axis=1)
    alpha = np.interp(t, [0.0, 1.0], [150.0, 255.0])[:, None]
    return np.round(np.hstack([rgb, alpha])).astype(np.uint8)


_LUT = _weight_lut()
#: Particle radii: 3D in mm from the lightest to the heaviest; 2D in image pixels.
RADIUS_3D_MM = (4.0, 16.0)
RADIUS_2D_PX = 2.5
#: What ``Recorder(video_size=)`` takes: the frames at the camera's size, or at the scoring level.
VIDEO_SIZES = ("full", "level")

#: JPEG quality of the logged video frames: about 18 KB a 640x480 frame, no visible loss
#: against 70 (24 KB) on the synthetic clips; the video is then under a third of the file.
JPEG_QUALITY = 60
#: BGR added (60%) to a background model's pixels that are not known.
BACKGROUND_UNKNOWN_TINT = np.array([0.6 * 255, 0.0, 0.6 * 255])


class RecordingError(JcmmError):
    """The recording cannot be written (one line naming the path)."""


def cpu_kernels() -> str:
    """The SIMD extensions of this CPU that OpenCV dispatches kernels to, e.g. ``"SSE4.1
    SSE4.2 AVX FP16 AVX2"``: machines that differ here can round floats differently (a
    rendered clip's pixels differ between AVX2 and AVX-512 kernels, docs/bug-reports.md)."""
    tokens = cv2.getCPUFeaturesLine().split()  # "*AVX2 *AVX512-SKX?": *, dispatched; ?, absent
    return " ".join(t.lstrip("*") for t in tokens if t.startswith("*") and not t.endswith("?"))


def versions() -> dict[str, str]:
    """The versions that made a recording: jcmm-viz, rerun-sdk and the numeric stack, and
    the platform with the CPU's SIMD kernels."""

    def dist(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "not installed"

    return {
        "jcmm_viz": __version__,
        "rerun_sdk": RERUN_VERSION,
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "numba": dist("numba"),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_kernels": cpu_kernels(),
    }


def _norm_root(root: str) -> str:
    root = root.strip("/")
    return f"{root}/" if root else ""


def _root_name(root: str) -> str:
    return root.strip("/")


def _root_label(root: str) -> str:
    name = _root_name(root)
    return {"jcmm": "JCMMPF", "spf": "SPF"}.get(name, name)


# ---------------------------------------------------------------------------------------------
# The camera entities, one per view


#: The camera entity of a one-view clip (and of every recording before multi-view clips).
ONE_CAMERA = "world/camera"
#: The parent of the camera entities of a multi-view clip: ``world/cameras/<view name>``.
CAMERAS = "world/cameras"


@dataclass(frozen=True)
class CameraView:
    """Where one view of the clip is logged.

    ``path`` holds the view's extrinsics (``Transform3D``), ``image`` = ``path/image`` its
    pinhole, its video frames and its 2D overlays. ``index`` is the view's place in
    ``clip.views`` (0: the view the events' pixels are in).
    """

    index: int
    name: str
    camera: Camera | None
    path: str

    @property
    def image(self) -> str:
        return f"{self.path}/image"

    @property
    def video(self) -> str:
        """The view's video frames, under its image (``path/image/video``)."""
        return f"{self.path}/image/video"


def camera_views(clip=None) -> list[CameraView]:
    """The camera entity of each view of ``clip``, in view order: ``world/camera`` for a clip
    with one view (or ``clip=None``), ``world/cameras/<name>`` for each view of a multi-view
    clip (the name escaped as an entity path part)."""
    views = tuple(getattr(clip, "views", ()) or ())
    if len(views) <= 1:
        name = views[0].name if views else "camera"
        return [CameraView(0, name, getattr(clip, "camera", None), ONE_CAMERA)]
    return [
        CameraView(i, v.name, v.camera, f"{CAMERAS}/{path_part(v.name)}")
        for i, v in enumerate(views)
    ]


# ---------------------------------------------------------------------------------------------
# Blueprint


def _eye(clip) -> rrb.EyeControls3D | None:
    """A 3D eye beside the camera, turned 35 degrees about the vertical, looking at the arm."""
    gt0 = clip.ground_truth_at(0)
    if gt0 is None:
        return None
    target = np.nanmean(gt0, axis=0)
    offset = clip.camera.centre_world - target
    a = np.deg2rad(35.0)
    rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    offset = rot @ offset * 0.25
    offset[2] += 0.15 * np.linalg.norm(offset)
    return rrb.EyeControls3D(
        position=(target + offset).tolist(), look_target=target.tolist(), eye_up=[0.0, 0.0, 1.0]
    )


def make_blueprint(
    clip=None, roots: Sequence[str] = ("",), *, fps: float | None = None
) -> rrb.Blueprint:
    """The default layout: 3D view(s), the camera view(s), error and ESS series, the summary.

    With one root ``""`` the classic layout; with several roots (``--compare``) one 3D view per
    root side by side. A multi-view clip shows a grid of its views (one 2D view per
    ``world/cameras/<name>``) beside the 3D view. Timeline ``frame``, paused (at the first
    frame).
    """
    roots = [_norm_root(r) for r in roots]
    eye = _eye(clip) if clip is not None else None
    cameras = camera_views(clip)

    def view3d(root: str) -> rrb.Spatial3DView:
        name = f"3D {_root_label(root)}" if root else "3D"
        contents = ["/world/**"] + ([f"/{root}world/**"] if root else [])
        contents += [
            f"- /{cam.image}/{other}**"
            for cam in cameras
            for other in roots
            if other and other != root
        ]
        return rrb.Spatial3DView(name=name, origin="/world", contents=contents, eye_controls=eye)

    def view2d(cam: CameraView) -> rrb.Spatial2DView:
        # Side by side, a camera view shows both trackers' particles and estimates; their
        # rectangles would hide each other, so they start hidden (tick them in the blueprint
        # panel).
        hidden = [f"- /{cam.image}/{r}rects/**" for r in roots] if len(roots) > 1 else []
        return rrb.Spatial2DView(
            name="Camera" if len(cameras) == 1 else cam.name,
            origin=f"/{cam.image}",
            contents=[f"/{cam.image}/**", *hidden],
        )

    def series(kind: str, title: str) -> list[rrb.TimeSeriesView]:
        return [
            rrb.TimeSeriesView(
                name=f"{title} {_root_label(r)}".strip(), origin=f"/{r}metrics/{kind}"
            )
            for r in roots
        ]

    def logs() -> list[rrb.TextLogView]:
        return [
            rrb.TextLogView(name=f"Fallbacks {_root_label(r)}".strip(), origin=f"/{r}log")
            for r in roots
        ] + [
            rrb.TextLogView(name=f"Lost {_root_label(r)}".strip(), origin=f"/{r}lost")
            for r in roots
        ]

    def summaries() -> list[rrb.TextDocumentView]:
        return [
            rrb.TextDocumentView(name=f"Summary {_root_label(r)}".strip(), origin=f"/{r}summary")
            for r in roots
        ]

    if len(cameras) == 1:
        camera: rrb.Spatial2DView | rrb.Grid = view2d(cameras[0])
    else:
        camera = rrb.Grid(*[view2d(cam) for cam in cameras], name="Cameras")
    if len(roots) == 1:
        shares = [3, 2] if len(cameras) == 1 else [1, 1]
        top = rrb.Horizontal(view3d(roots[0]), camera, column_shares=shares)
        bottom = rrb.Horizontal(
            *series("error", "Error (mm)"),
            rrb.Tabs(
                *series("ess", "ESS"),
                *series("flags", "Resampled / fallback"),
                *series("lost", "Lost (detector)"),
                *series("likelihood", "Likelihood (best particle)"),
                *logs(),
            ),
            *summaries(),
            column_shares=[2, 2, 2],
        )
    else:
        top = rrb.Horizontal(*[view3d(r) for r in roots], camera)
        bottom = rrb.Horizontal(
            rrb.Tabs(*series("error", "Error (mm)")),
            rrb.Tabs(
                *series("ess", "ESS"),
                *series("flags", "Resampled / fallback"),
                *series("lost", "Lost (detector)"),
                *series("likelihood", "Likelihood (best particle)"),
                *logs(),
            ),
            rrb.Tabs(*summaries()),
        )
    return rrb.Blueprint(
        rrb.Vertical(top, bottom, row_shares=[3, 2]),
        rrb.TimePanel(timeline="frame", play_state="paused", fps=fps, state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=False,
    )


# ---------------------------------------------------------------------------------------------
# The recording (stream + sinks + temporary file)


class Recording:
    """A ``RecordingStream`` writing ``path`` (and optionally a live viewer).

    A regular file is written as ``.<name>.<pid>.<random>.tmp`` beside ``path`` (links
    followed) and renamed onto it by :meth:`close`, so a reader never sees a half-written
    file under the final name and an existing file is replaced whole or not at all (see
    :mod:`jcmm_viz.outputs`). A character device (``/dev/null``) or a FIFO is written
    straight through, never replaced; a FIFO needs a reader. An unwritable ``path`` raises
    :class:`RecordingError` at once. ``spawn`` starts a Rerun viewer and streams to it live;
    ``connect`` streams to a running viewer at that URL (e.g.
    ``rerun+http://127.0.0.1:9876/proxy``). ``path=None`` with a viewer writes no file.

    ``lazy=True`` keeps what is logged in memory and opens the file (and the live viewer)
    only at :meth:`begin` (the CLI calls it at the first tracked frame); a lazy recording
    closed before :meth:`begin` writes nothing and leaves ``path`` untouched, like
    :meth:`discard`.

    Usable as a context manager; leaving it (even by an exception) flushes and closes the
    stream, keeping what was logged.
    """

    def __init__(
        self,
        path: str | os.PathLike | None,
        *,
        blueprint: rrb.Blueprint | None = None,
        spawn: bool = False,
        connect: str | None = None,
        recording_name: str | None = None,
        lazy: bool = False,
    ) -> None:
        self.path = None if path is None else Path(os.fspath(path))
        #: Whether a live viewer is a sink (spawned or connected).
        self.live = bool(spawn or connect)
        self.temp_path: Path | None = None
        #: Whether the file is written straight through (a character device or a FIFO).
        self.through = False
        self.closed = False
        self._written: Path | None = None
        #: Whether the sinks are attached (what is logged reaches the file and the viewer).
        self.begun = False
        #: The clip's SHA-256 digests, computed once by the first recorder.
        self.digests: dict[str, str] | None = None
        #: Problems that did not stop the recording (e.g. an unreachable live viewer).
        self.warnings: list[str] = []
        #: Why the file can no longer be written (a full disk), once it cannot: the line
        #: :class:`RecordingError` says; the file is then removed, not renamed into place.
        self.failure: str | None = None
        if self.path is None and not spawn and connect is None:
            raise ValueError("a Recording needs a path, spawn=True or a connect URL")
        if self.path is not None:
            self.through = _check_target(self.path)
            if not self.through:
                self.temp_path = _reserve_temp(self.path)
        self._sinks: list[Any] = []
        try:
            self.stream = rr.RecordingStream(APPLICATION_ID, send_properties=True)
            if spawn:
                try:
                    rr.spawn(
                        connect=False,
                        recording=self.stream,
                        hide_welcome_screen=True,
                        executable_path=viewer_executable(),
                    )
                except Exception as exc:
                    raise RecordingError(
                        f"cannot start the Rerun viewer: {_one_line(exc)}"
                    ) from None
                connect = connect or DEFAULT_VIEWER_URL
            if connect is not None:
                try:
                    self._sinks.append(rr.GrpcSink(connect))
                except Exception as exc:
                    raise RecordingError(f"--connect {connect}: {_one_line(exc)}") from None
            if blueprint is not None:
                self.stream.send_blueprint(blueprint, make_active=True, make_default=True)
            if recording_name:
                self.stream.send_recording_name(recording_name)
            if not lazy:
                self.begin()
        except BaseException:
            self.discard()
            raise

    def begin(self) -> None:
        """Attach the file and the live viewer: what was logged so far, and everything after,
        reaches them. Idempotent; raises :class:`RecordingError` for a FIFO left without a
        reader."""
        if self.begun or self.closed:
            return
        self.begun = True
        sinks = list(self._sinks)
        fifo = self.through and target_kind(self.path) == FIFO
        if self.path is not None:
            target = self.temp_path if self.temp_path is not None else self.path
            if fifo:
                # Rerun would block in open() until a reader comes: hold the write end (this
                # fails at once without a reader) until the sink has its own.
                try:
                    held = hold_fifo(self.path)
                except OSError as exc:
                    held, fifo = None, False
                    why = exc.strerror
                else:
                    why = "no process reads it"
                if held is None:
                    raise RecordingError(
                        f"{self.path}: cannot write the recording to this FIFO ({why})"
                    ) from None
            sinks.insert(0, rr.FileSink(str(target), write_footer=WRITE_FOOTER))
        try:
            self.stream.set_sinks(*sinks)
        except Exception as exc:  # the first bytes cannot be written (e.g. /dev/full)
            self._fail(exc)
        finally:
            if fifo:
                release_fifo(self.path)

    def check_room(self, needed: int) -> None:
        """Raise :class:`RecordingError` when the file's folder has less than ``needed``
        bytes free. Stopping before Rerun's writer meets a full disk keeps the file whole and
        readable with every frame sent so far; a writer that meets one loses the file (it
        gets no footer), and in Rerun 0.41 the stream's flush can then wait for ever."""
        if self.path is None or self.through or not self.begun or self.closed:
            return
        free = _free_bytes(real_target(self.path).parent)
        if free is not None and free < needed:
            raise RecordingError(
                f"{self.path}: the disk is nearly full ({free / 2**20:.1f} MiB free, the next "
                f"frames need about {needed / 2**20:.1f} MiB), so the recording stops here"
            )

    def _fail(self, exc: BaseException) -> None:
        """Record why the file cannot be written (:meth:`_failed`) and raise it."""
        self._failed(exc)
        raise RecordingError(self.failure) from None

    def _failed(self, exc: BaseException) -> None:
        """Record in :attr:`failure` why the file cannot be written: a full disk, or what
        Rerun's writer said (``exc``)."""
        free = _free_bytes(real_target(self.path).parent)
        full = free is not None and free < _FULL_BYTES
        why = "no space left on the device" if full else f"Rerun's writer: {_one_line(exc)}"
        self.failure = f"{self.path}: cannot write the recording ({why})"

    @property
    def writable(self) -> bool:
        """Whether what is logged still reaches the file: not closed, nor failed."""
        return not self.closed and self.failure is None

    def discard(self) -> None:
        """Drop the recording: end the stream and remove the temporary file, leaving ``path``
        as it was (what was already written through to a device or FIFO stays written)."""
        stream = getattr(self, "stream", None)
        if stream is not None and not self.closed:
            stream.disconnect()
        if self.temp_path is not None:
            remove_temp(self.temp_path)
        self.closed = True

    def close(self) -> Path | None:
        """Flush, end the stream (writing the file's footer) and rename it into place.

        Returns the final path (None without a file, or when a lazy recording never began
        and so wrote nothing). Safe to call twice. Raises :class:`RecordingError` when the
        file could not be written whole (a full disk: it has no footer); the temporary file
        is then removed and ``path`` left as it was.
        """
        if self.closed:
            if self.failure is not None:
                raise RecordingError(self.failure)
            return self._written
        if not self.begun:
            self.discard()
            return None
        self.closed = True
        flushed: Exception | None = None
        try:
            if self.failure is None:
                self.stream.flush(timeout_sec=_FLUSH_TIMEOUT_S)
        except Exception as exc:
            flushed = exc
        finally:
            if (flushed is not None or self.failure is not None) and not self.live:
                self._disconnect_dead_writer()
            else:
                self.stream.disconnect()
        if self.failure is None and self.path is not None:
            cut_short = (
                not _has_footer(self.temp_path)
                if self.temp_path is not None
                else flushed is not None and not self.live
            )
            if cut_short:
                self._failed(flushed or RuntimeError("the file has no footer"))
        if self.failure is not None:
            if self.temp_path is not None:
                remove_temp(self.temp_path)
            raise RecordingError(self.failure)
        if flushed is not None:  # a live viewer that cannot be reached; the file is fine
            self.warnings.append(f"the live stream failed: {_one_line(flushed)}")
        if self.temp_path is not None and self.path is not None:
            try:
                move_into_place(self.temp_path, self.path)
            except OSError as exc:
                remove_temp(self.temp_path)
                raise RecordingError(
                    f"{self.path}: cannot write the recording ({exc.strerror or exc})"
                ) from None
        self._written = self.path
        return self.path

    def _disconnect_dead_writer(self) -> None:
        """End a stream whose file writer failed. Rerun 0.41 can wait for ever for such a
        writer, so this waits a little on a thread of its own; should it not return, the
        SDK's own shutdown at exit (which would wait the same way) is unregistered."""
        done = threading.Event()

        def disconnect() -> None:
            try:
                self.stream.disconnect()
            except Exception:
                pass
            finally:
                done.set()

        threading.Thread(target=disconnect, name="jcmm-viz-disconnect", daemon=True).start()
        if not done.wait(_DEAD_WRITER_WAIT_S):
            rr.unregister_shutdown()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def viewer_executable() -> str | None:
    """The ``rerun`` viewer to spawn: the one on PATH, else the one installed beside this
    Python (a virtual environment run without activating it, ``venv/bin/jcmm-viz``, has
    rerun-sdk's ``rerun`` in its ``bin`` but not on PATH), else None (the SDK's own search
    and its message)."""
    found = shutil.which("rerun")
    if found:
        return found
    beside = Path(sys.executable).parent / "rerun"
    return str(beside) if beside.is_file() and os.access(beside, os.X_OK) else None


def _free_bytes(folder: Path) -> int | None:
    """Bytes free to this user in ``folder``'s file system (None when it cannot be told)."""
    try:
        info = os.statvfs(folder)
    except (OSError, AttributeError):
        return None
    return info.f_bavail * info.f_frsize


def _has_footer(path: Path) -> bool:
    """Whether the file ``path`` ends with an ``.rrd`` footer (always, without the footer)."""
    if not WRITE_FOOTER:
        return True
    try:
        with open(path, "rb") as file:
            size = file.seek(0, os.SEEK_END)
            if size < len(FOOTER_MAGIC) + 4:
                return False
            file.seek(size - len(FOOTER_MAGIC) - 4)
            return file.read(len(FOOTER_MAGIC)) == FOOTER_MAGIC
    except OSError:
        return False


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _check_target(path: Path) -> bool:
    """Whether ``path`` is written through (a character device or a FIFO); RecordingError
    for what cannot hold a recording. Regular files and missing paths need their folder."""
    kind = target_kind(path)
    if kind in THROUGH:
        return True
    if kind == "folder":
        raise RecordingError(f"{path}: is a directory, not a recording file")
    if kind not in (REGULAR, MISSING):
        raise RecordingError(f"{path}: is a {kind}, not a recording file")
    parent = real_target(path).parent
    if not parent.is_dir():
        shown = path.parent if str(path.parent) else Path(".")
        why = "is not a directory" if parent.exists() else "does not exist"
        raise RecordingError(f"{path}: cannot write the recording: {shown} {why}")
    return False


def _reserve_temp(path: Path) -> Path:
    """Create the temporary file beside ``path``, or fail with one clear line."""
    try:
        return reserve_temp(path)
    except OSError as exc:
        raise RecordingError(
            f"{path}: cannot write the recording ({exc.strerror or exc})"
        ) from None


# ---------------------------------------------------------------------------------------------
# The observer


class Recorder:
    """Log a tracking run into a Rerun recording, frame by frame (a pipeline observer).

    Each call keeps the frame's event (and starts encoding its JPEG on a worker thread); every
    ``batch`` frames (or ``max_delay`` seconds) the kept frames are sent with one
    ``send_columns`` call per entity, which keeps the cost per frame and the memory small and
    flat. :meth:`finish` and :meth:`close` send what is still kept, so a run stopped part-way
    records every frame it processed.

    Args:
        sink: a path (a :class:`Recording` with the default blueprint is made and owned) or a
            :class:`Recording` shared with other recorders (then closing it is the caller's).
        clip: the :class:`jcmm_viz.clip.Clip` being tracked.
        config: the tracker's configuration (stored as a recording property).
        video: log each frame as a JPEG (``--no-video``: False).
        video_size: ``"full"``: each view's frames as given, at the camera's size;
            ``"level"``: at the view's scoring level (``config.max_image_side``), the pixels
            the tracker scored, scaled up in the viewer by a static ``Transform3D`` on the
            video entity (``image/video``) so that they lie under the full-size overlays; a
            full-size frame given is averaged down first. Smaller and cheaper to encode where
            frames are large (the real footage's 1080x1920 is scored at 540x960).
        root: a prefix for this tracker's entities (``"jcmm"``, ``"spf"``); ``""`` for one.
        shared: log the things trackers share (camera, video, ground truth, the clip's and
            the software's properties); one recorder of a recording does it.
        command: the command line as typed (default ``jcmm-viz`` and ``sys.argv[1:]``).
        redact: leave the command line and the working directory out of the recording, and
            store the clip's file names instead of its paths.
        jpeg_quality: JPEG quality of the video frames.
        batch, max_delay: send the kept frames when there are ``batch`` of them or the
            oldest is ``max_delay`` seconds old (what a live viewer lags behind by; by default
            0.5 s with a live viewer, no limit for a file alone). Fewer, bigger sends are
            cheaper and leave fewer chunks (the file sink keeps a little metadata per chunk
            for the file's footer until the end).
        spawn, connect: see :class:`Recording` (only when ``sink`` is a path).
        lost: the run's :class:`~jcmm_viz.lost.LostDetector` (share it with
            ``pipeline.run(..., lost=)``); by default the recorder feeds its own.
        clip_options: how the clip was loaded, as ``load_clip``'s keywords (``views``,
            ``camera``, ``keep_first_frames``, ``joint_map``), stored so that ``jcmm-viz
            replay`` loads the same clip (see :data:`jcmm_viz.rrd.CLIP_PROPERTY`).
        backgrounds: the views' backgrounds the tracker uses (``pipeline.learn_backgrounds``;
            share them with ``pipeline.run(..., backgrounds=)`` to decode them once); by
            default the recorder learns them itself when the foreground cue is on.
    """

    def __init__(
        self,
        sink: str | os.PathLike | Recording,
        clip,
        config: TrackerConfig,
        *,
        video: bool = True,
        video_size: str = "full",
        root: str = "",
        shared: bool = True,
        command: Sequence[str] | str | None = None,
        redact: bool = False,
        jpeg_quality: int = JPEG_QUALITY,
        batch: int = 64,
        max_delay: float | None = None,
        spawn: bool = False,
        connect: str | None = None,
        lost: LostDetector | None = None,
        clip_options: dict | None = None,
        backgrounds: tuple | None = None,
    ) -> None:
        self.clip = clip
        self.backgrounds = backgrounds
        self.clip_options = dict(clip_options or {})
        self.config = config
        #: What the clip changed in the configuration (the property and the summary's line).
        self.applied = _applied(config, clip)
        self.lost = LostDetector(config) if lost is None else lost
        self.video = bool(video)
        if video_size not in VIDEO_SIZES:
            raise ValueError(f"video_size must be one of {VIDEO_SIZES}, got {video_size!r}")
        self.video_size = video_size
        self.root = _norm_root(root)
        self.shared = shared
        self.jpeg_params = [int(cv2.IMWRITE_JPEG_QUALITY), int(jpeg_quality)]
        if command is None:
            command = ["jcmm-viz", *sys.argv[1:]]
        self.redact = bool(redact)
        self.command = (
            "" if redact else command if isinstance(command, str) else shlex.join(command)
        )
        self.batch = max(1, int(batch))
        self.frames = 0
        self.first_frame: int | None = None
        self.last_frame: int | None = None
        self.finished = False
        self._kept: list[_Frame] = []
        self._kept_since = 0.0
        #: Bytes the disk must have free at the next frame (0: no check due).
        self._room_due = 0
        self._encoder: ThreadPoolExecutor | None = None
        if isinstance(sink, Recording):
            self.recording, self._owns = sink, False
        else:
            self.recording = Recording(
                sink,
                blueprint=make_blueprint(clip, (self.root,), fps=clip.fps),
                spawn=spawn,
                connect=connect,
                recording_name=clip.title,
            )
            self._owns = True
        self.rec = self.recording.stream
        if max_delay is None:
            max_delay = 0.5 if self.recording.live else float("inf")
        self.max_delay = float(max_delay)
        sk = clip.skeleton
        self.joints = sk.joints
        r = self.root
        #: The camera entity of each view (``world/camera`` for one view).
        self._views = camera_views(clip)
        #: Each view's scoring level: the backgrounds' size, and the video's with "level".
        self._levels = [
            1.0 if v.camera is None else pyramid_scale(v.camera.image_size, config.max_image_side)
            for v in self._views
        ]
        self._paths = {
            "estimate": f"{r}world/estimate",
            "flags": f"{r}metrics/flags",
            "log": f"{r}log",
            "lost": f"{r}lost",
            "threshold": f"{r}metrics/error/threshold",
            "summary": f"{r}summary",
        }
        self._p3d = [f"{r}world/particles/{path_part(j)}" for j in sk.joints]
        self._sphere = [f"{r}world/constraints/{path_part(j)}" for j in sk.joints]
        #: Per view: this root's 2D overlays under the view's image.
        self._overlays = [_Overlays(view.image, r, sk.joints) for view in self._views]
        self._error = [f"{r}metrics/error/{path_part(j)}" for j in sk.joints]
        self._ess = [f"{r}metrics/ess/{path_part(j)}" for j in sk.joints]
        self._lost = [f"{r}metrics/lost/{path_part(j)}" for j in sk.joints]
        self._likelihood = [f"{r}metrics/likelihood/{path_part(j)}" for j in sk.joints]
        #: Per joint, the names of the log-likelihood components recorded so far, in the order
        #: they first came (a name once recorded is recorded at every later frame).
        self._components: list[list[str]] = [[] for _ in sk.joints]
        self._series_logged: set[tuple[int, str]] = set()
        self._styled: set[str] = set()  # entities whose static style is logged (lazily)
        self._tracked: list[int] | None = None
        try:
            if self.recording.digests is None:
                self.recording.digests = clip.sha256()
            self.digests = self.recording.digests
            self._log_static()
            if self.shared and self.video:
                self._encoder = ThreadPoolExecutor(1, thread_name_prefix="jcmm-viz-jpeg")
        except BaseException:
            self.close()
            raise

    # -- static things, once ---------------------------------------------------------------
    def _log_static(self) -> None:
        rec, sk = self.rec, self.clip.skeleton
        keypoint_ids = np.arange(len(sk.joints), dtype=np.uint16)
        keypoints = [rr.AnnotationInfo(id=i, label=n) for i, n in enumerate(sk.joints)]
        bones = [(int(p), int(c)) for p, c in sk.bones]
        context = rr.AnnotationContext(
            [
                rr.ClassDescription(
                    info=rr.AnnotationInfo(id=cid, label=label, color=colour),
                    keypoint_annotations=keypoints,
                    keypoint_connections=bones,
                )
                for cid, label, colour in _CLASS_INFO
            ]
        )
        if self.root:  # annotation contexts apply to the subtree they are logged on
            rec.log(f"{self.root}world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, context, static=True)
        if self.shared:
            rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, context, static=True)
            for view in self._views:
                self._log_camera(view)
            self._log_backgrounds()
            for path, radius in (
                ("world/ground_truth", 12.0),
                *((f"{view.image}/ground_truth", -4.0) for view in self._views),
            ):
                kind = rr.Points3D if path == "world/ground_truth" else rr.Points2D
                rec.log(
                    path,
                    kind.from_fields(
                        class_ids=[CLASS_GROUND_TRUTH],
                        keypoint_ids=keypoint_ids,
                        radii=[radius],
                        show_labels=path == "world/ground_truth",
                    ),
                    static=True,
                )
            rec.send_property(CLIP_PROPERTY, self._clip_values())
            synth = _synth_block(self.clip.sidecar_path)
            if synth is not None:
                rec.send_property("synth", _synth_values(synth))
            rec.send_property("software", rr.AnyValues(**versions()))
            if self.redact:
                rec.send_property("command", rr.AnyValues(redacted=True))
            else:
                rec.send_property(
                    "command", rr.AnyValues(command_line=self.command, cwd=os.getcwd())
                )
        name = _root_name(self.root)
        rec.send_property(tracker_property(name), rr.AnyValues(**self.config.as_dict()))
        if self.applied:
            rec.send_property(applied_property(name), rr.AnyValues(**self.applied))
        cls = [ROOT_CLASSES.get(name, CLASS_ESTIMATE)]
        rec.log(
            self._paths["estimate"],
            rr.Points3D.from_fields(
                class_ids=cls, keypoint_ids=keypoint_ids, radii=[14.0], show_labels=False
            ),
            static=True,
        )
        for overlays in self._overlays:
            rec.log(
                overlays.estimate,
                rr.Points2D.from_fields(
                    class_ids=cls, keypoint_ids=keypoint_ids, radii=[-5.0], show_labels=False
                ),
                static=True,
            )
        for k, j in enumerate(sk.joints):
            colour = JOINT_COLOURS[k % len(JOINT_COLOURS)]
            names = [f"{j} x", f"{j} y", f"{j} z", f"{j} 3D"]
            rec.log(
                self._error[k],
                rr.SeriesLines(
                    names=names,
                    colors=[*_AXIS_COLOURS, colour],
                    widths=[1.0, 1.0, 1.0, 2.0],
                    visible_series=[False, False, False, True],
                ),
                static=True,
            )
        rec.log(
            self._paths["threshold"],
            rr.SeriesLines(
                names=[f"lost: 3D error over {LOST_THRESHOLD_MM:g} mm"],
                colors=[(150, 150, 150)],
                widths=[1.0],
            ),
            static=True,
        )

    def _clip_values(self) -> rr.AnyValues:
        """The ``clip`` property: the files, their digests, every view and what chose them
        (the fields are described at :data:`jcmm_viz.rrd.CLIP_PROPERTY`)."""
        clip, digests = self.clip, self.digests

        def where(path) -> str:
            # Where replay looks first (then beside the recording); names only with redact.
            path = Path(path)
            return path.name if self.redact else str(path)

        video, sidecar = Path(clip.video_path), Path(clip.sidecar_path)
        views = clip.views
        by_view = digests.get("views") or {views[0].name: digests["video"]}
        values = dict(
            video=video.name,
            sidecar=sidecar.name,
            video_path=where(video),
            sidecar_path=where(sidecar),
            schema=_clip_schema(sidecar),
            frame_count=int(clip.frame_count),
            fps=float(clip.fps),
            video_sha256=digests["video"],
            sidecar_sha256=digests["sidecar"],
            view_names=[view.name for view in views],
            view_videos=[Path(view.video_path).name for view in views],
            view_video_paths=[where(view.video_path) for view in views],
            view_sha256=[by_view[view.name] for view in views],
            view_image_sizes=["x".join(map(str, view.camera.image_size)) for view in views],
            joints=list(clip.skeleton.joints),
            image_size=list(clip.camera.image_size),
        )
        backgrounds = digests.get("backgrounds") or {}
        # "" for a view without a background file; stored always, so that replay can tell a
        # recording without backgrounds from one made before they were digested.
        values["view_background_sha256"] = [backgrounds.get(view.name, "") for view in views]
        options = self.clip_options
        if options.get("views") is not None:
            values["views_chosen"] = list(options["views"])
        values["keep_first_frames"] = bool(options.get("keep_first_frames"))
        for key, name in (("camera", "camera_cal"), ("joint_map", "joint_map")):
            path = options.get(key)
            if isinstance(path, (str, os.PathLike)):
                values[name] = where(path)
                values[f"{name}_sha256"] = _file_sha256(Path(path))
        return rr.AnyValues(**values)

    def _log_camera(self, view: CameraView) -> None:
        """A view's camera: its extrinsics on ``view.path``, its intrinsics (and distortion,
        for reference) on ``view.image``; the image plane a third of the way to the arm."""
        cam = view.camera
        self.rec.log(
            view.path,
            rr.Transform3D(
                translation=cam.t, mat3x3=cam.R, relation=rr.TransformRelation.ChildFromParent
            ),
            static=True,
        )
        gt0 = self.clip.ground_truth_at(0)
        distance = 1000.0
        if gt0 is not None:
            depth = cam.world_to_camera(np.nan_to_num(gt0))[:, 2]
            distance = float(max(100.0, 0.3 * np.median(depth)))
        self.rec.log(
            view.image,
            rr.Pinhole(
                image_from_camera=cam.K,
                resolution=list(cam.image_size),
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=distance,
            ),
            rr.DynamicArchetype(
                "Camera", components={"distortion": np.asarray(cam.dist, dtype=np.float64)}
            ),
            static=True,
        )
        level = self._levels[view.index]
        if self.video and self.video_size == "level" and level != 1.0:
            self.rec.log(view.video, _level_transform(level), static=True)

    def _log_backgrounds(self) -> None:
        """Each view's background model under its image (``image/background``, static, drawn
        below the video: hide the video to see it), where the foreground cue has one; the
        pixels where it is not known tinted magenta."""
        if not (self.video and self.config.foreground):
            return
        backgrounds = self.backgrounds
        if backgrounds is None:
            from jcmm_viz.pipeline import clip_config, learn_backgrounds

            backgrounds = learn_backgrounds(self.clip, clip_config(self.config, self.clip))
        for view, background in zip(self._views, backgrounds, strict=True):
            if background is None or view.camera is None:
                continue
            image = background.image.copy()
            unknown = ~background.known
            image[unknown] = (0.4 * image[unknown] + BACKGROUND_UNKNOWN_TINT).astype(np.uint8)
            ok, jpeg = cv2.imencode(".jpg", image, self.jpeg_params)
            if not ok:  # pragma: no cover - OpenCV encodes any uint8 BGR image
                continue
            path = f"{view.image}/background"
            height, width = image.shape[:2]
            level = self._levels[view.index]
            if level != 1.0 and level_of((width, height), view.camera.image_size, level):
                self.rec.log(path, _level_transform(level), static=True)
            self.rec.log(
                path,
                rr.EncodedImage(
                    contents=jpeg.tobytes(), media_type=rr.MediaType.JPEG, draw_order=-20.0
                ),
                static=True,
            )

    def _log_tracked_static(self, event: FrameEvent) -> None:
        """Styles of the tracked joints' entities, once they are known (first frame).

        A joint without particles (a held root) gets no particle, rectangle, sphere or ESS
        entity at all.
        """
        rec = self.rec
        self._tracked = [s.joint for s in event.joints if s.n_particles > 0]
        names, colours, markers = [], [], []
        for j in self._tracked:
            colour = JOINT_COLOURS[j % len(JOINT_COLOURS)]
            rec.log(
                self._ess[j],
                rr.SeriesLines(names=[f"{self.joints[j]} ESS"], colors=[colour]),
                static=True,
            )
            rec.log(
                f"{self._likelihood[j]}/total",
                rr.SeriesLines(names=[f"{self.joints[j]} log-likelihood"], colors=[colour]),
                static=True,
            )
            rec.log(
                self._lost[j],
                rr.SeriesPoints(
                    names=[f"{self.joints[j]} lost"],
                    colors=[colour],
                    markers=["cross"],
                    marker_sizes=[4.0],
                ),
                static=True,
            )
            for overlays in self._overlays:
                rec.log(
                    overlays.particles[j],
                    rr.Points2D.from_fields(radii=[RADIUS_2D_PX]),
                    static=True,
                )
                rec.log(overlays.rects[j], rr.LineStrips2D.from_fields(radii=[-0.75]), static=True)
            if event.joints[j].parent >= 0:  # a tracked root has no constraint sphere
                rec.log(
                    self._sphere[j],
                    rr.Ellipsoids3D.from_fields(
                        colors=[(*colour, 90)],
                        fill_mode=rr.components.FillMode.MajorWireframe,
                        line_radii=[-0.6],
                    ),
                    static=True,
                )
            names += [f"{self.joints[j]} resampled", f"{self.joints[j]} fallback"]
            colours += [JOINT_COLOURS[j % len(JOINT_COLOURS)], (220, 0, 0)]
            markers += ["circle", "cross"]
        if names:
            self.rec.log(
                self._paths["flags"],
                rr.SeriesPoints(
                    names=names,
                    colors=colours,
                    markers=markers,
                    marker_sizes=[2.0, 4.0] * len(self._tracked),
                ),
                static=True,
            )

    # -- per frame ---------------------------------------------------------------------------
    def _at_level(self, v: int, image: np.ndarray | None) -> np.ndarray | None:
        """View ``v``'s frame at its scoring level (a frame already there as it is)."""
        camera = self._views[v].camera if v < len(self._views) else None
        if image is None or camera is None:
            return image
        return at_level(image, camera.image_size, self._levels[v])

    def _check_full(self, images: tuple) -> None:
        """A full-size video needs full-size frames (``pipeline.run(level_frames=True)``
        hands the scoring level's: record those with ``video_size="level"``)."""
        for view, image in zip(self._views, images, strict=False):
            if image is None or view.camera is None:
                continue
            height, width = image.shape[:2]
            if (width, height) != tuple(view.camera.image_size):
                w, h = view.camera.image_size
                raise ValueError(
                    f"a {width}x{height} frame of view {view.name} for a full-size video "
                    f"({w}x{h}): record frames at their scoring level with video_size='level'"
                )

    def __call__(self, event: FrameEvent, image: np.ndarray | Sequence[np.ndarray] | None) -> None:
        """Keep one frame: ``image`` is its BGR frame, or one per view (a multi-view clip)."""
        if self.recording.failure is not None:
            raise RecordingError(self.recording.failure)
        if self.recording.closed:
            raise RecordingError("the recording is closed")
        if self._kept and (
            len(self._kept) >= self.batch or time.monotonic() - self._kept_since > self.max_delay
        ):
            self.flush()
        if self._room_due:  # a batch was sent: the run stops here unless as much fits again
            needed, self._room_due = self._room_due, 0
            self.recording.check_room(needed)
        if self._tracked is None:
            self._log_tracked_static(event)
        jpeg = None
        if self._encoder is not None and image is not None:
            images = tuple(image) if isinstance(image, (tuple, list)) else (image,)
            if self.video_size == "level":
                images = tuple(self._at_level(v, im) for v, im in enumerate(images))
            else:
                self._check_full(images)
            jpeg = self._encoder.submit(_encode_jpegs, images, self.jpeg_params)
        verdict = self.lost(event)
        if event.any_fallback or verdict.any_lost:
            self.rec.set_time("frame", sequence=event.frame)
            self.rec.set_time("time", duration=event.time)
        if event.any_fallback:
            which = ", ".join(s.name for s in event.joints if s.fallback)
            self.rec.log(
                self._paths["log"],
                rr.TextLog(
                    f"frame {event.frame}: every particle of {which} scored zero; fallback",
                    level="WARN",
                ),
            )
        if verdict.any_lost:
            which = "; ".join(f"{v.name} ({v.reason})" for v in verdict.lost_joints)
            self.rec.log(
                self._paths["lost"], rr.TextLog(f"frame {event.frame}: lost {which}", level="WARN")
            )
        if not self._kept:
            self._kept_since = time.monotonic()
        # One append per frame: a Ctrl-C lands before or after it, never half-way.
        self._kept.append(_Frame(event, jpeg, tuple(v.lost for v in verdict.joints)))
        self.frames += 1
        if self.first_frame is None:
            self.first_frame = event.frame
        self.last_frame = event.frame

    def flush(self) -> None:
        """Send the kept frames (one ``send_columns`` per entity); the next frame, before it
        is kept, checks that the disk has room for as much again
        (:meth:`Recording.check_room`)."""
        kept = self._kept
        if not kept or not self.recording.writable:
            return
        send = self.rec.send_columns
        every = _index(kept)
        k = len(self.joints)
        if self.shared:
            gt, lengths = _ground_truth_rows([r.event.ground_truth for r in kept], 3)
            send("world/ground_truth", every, rr.Points3D.columns(positions=gt).partition(lengths))
        est = np.concatenate([r.event.estimate for r in kept])
        send(
            self._paths["estimate"],
            every,
            rr.Points3D.columns(positions=est).partition([k] * len(kept)),
        )
        self._send_lossless(est, every, len(kept))
        styles = {j: self._send_joint(j, kept, every) for j in self._tracked or ()}
        for view, overlays in zip(self._views, self._overlays, strict=True):
            self._send_view(view, overlays, kept, every, styles)
        if self._tracked:
            flags = np.array(
                [
                    [
                        f
                        for j in self._tracked
                        for f in (r.event.joints[j].resampled, r.event.joints[j].fallback)
                    ]
                    for r in kept
                ],
                dtype=np.float64,
            )
            send(self._paths["flags"], every, rr.Scalars.columns(scalars=flags))
            for j in self._tracked:
                lost = np.array([float(r.lost[j]) for r in kept])
                send(self._lost[j], every, rr.Scalars.columns(scalars=lost))
        with_gt = [r for r in kept if r.event.ground_truth is not None]
        if with_gt:
            diff = np.stack([r.event.estimate - r.event.ground_truth for r in with_gt])  # (F, K, 3)
            errors = np.concatenate([diff, np.linalg.norm(diff, axis=2, keepdims=True)], axis=2)
            known = np.isfinite(errors).all(axis=2)
            send(
                self._paths["threshold"],
                _index(with_gt),
                rr.Scalars.columns(scalars=np.full(len(with_gt), LOST_THRESHOLD_MM)),
            )
            for j in range(k):
                rows = [r for r, ok in zip(with_gt, known[:, j], strict=True) if ok]
                if rows:
                    send(
                        self._error[j],
                        _index(rows),
                        rr.Scalars.columns(scalars=errors[known[:, j], j]),
                    )
        self._room_due = 2 * self._batch_bytes(kept) + ROOM_RESERVE  # this batch and the next
        self._kept = []

    def _batch_bytes(self, kept: list[_Frame]) -> int:
        """About how many bytes the frames ``kept`` add to the file, rather more than less:
        their JPEGs, and for every particle its 3D and each view's 2D share."""
        per_particle = _PARTICLE_BYTES_3D + _PARTICLE_BYTES_VIEW * len(self._views)
        total = 4096 * len(kept)
        for r in kept:
            total += per_particle * sum(step.n_particles for step in r.event.joints)
            if self.shared and r.jpeg is not None:
                total += sum(len(b) for b in r.jpeg.result() if b is not None)
        return total

    def _send_lossless(self, est: np.ndarray, every: list[rr.TimeColumn], frames: int) -> None:
        """The estimates as float64, bit for bit (``Estimate:xyz_f64``, what replay checks):
        the Points3D positions are float32."""
        values = pa.array(np.ascontiguousarray(est, dtype=np.float64).reshape(-1))
        lossless = rr.DynamicArchetype.columns(
            ESTIMATE_ARCHETYPE, components={ESTIMATE_F64: values}
        )
        self.rec.send_columns(
            self._paths["estimate"], every, lossless.partition([est.size // frames] * frames)
        )

    def _send_joint(self, j: int, kept: list[_Frame], every: list[rr.TimeColumn]) -> _Style | None:
        """Joint j's 3D entities (particles, sphere) and ESS; returns the colours its 2D
        overlays take in every view (None: no particles)."""
        send = self.rec.send_columns
        steps = [r.event.joints[j] for r in kept]
        counts = [s.n_particles for s in steps]
        if not sum(counts):
            return None
        w = np.concatenate([s.weights for s in steps])
        starts = np.cumsum([0, *counts[:-1]])
        top = np.repeat(np.maximum.reduceat(w, starts), counts)
        with np.errstate(invalid="ignore", divide="ignore"):
            rel = np.where(top > 0, w / top, 1.0)
        rel = np.clip(np.nan_to_num(rel, nan=1.0), 0.0, 1.0)
        colours = _LUT[(rel * 255.0).astype(np.uint8)]
        lo, hi = RADIUS_3D_MM
        points = rr.Points3D.columns(
            positions=np.concatenate([s.particles for s in steps]),
            colors=colours,
            radii=(lo + (hi - lo) * rel).astype(np.float32),
        )
        extra = rr.DynamicArchetype.columns(
            "Particle",
            components={
                "weight": pa.array(w),
                "log_likelihood": pa.array(
                    np.concatenate([s.log_likelihoods for s in steps]).astype(np.float32)
                ),
                "visible": pa.array(np.concatenate([s.visible for s in steps])),
            },
        )
        parts = self._component_columns(j, steps, counts)
        columns = [*points.partition(counts), *extra.partition(counts)]
        if parts:
            columns += _components_columns(parts).partition(counts)
        send(self._p3d[j], every, columns)
        self._send_best(j, steps, starts, parts, every)
        strip_colours = np.empty((len(w), 4), np.uint8)
        strip_colours[:, :3] = JOINT_COLOURS[j % len(JOINT_COLOURS)]
        strip_colours[:, 3] = (25.0 + 200.0 * rel).astype(np.uint8)
        ess = np.array([s.ess for s in steps], dtype=np.float64)
        send(self._ess[j], every, rr.Scalars.columns(scalars=ess))
        spheres = [i for i, s in enumerate(steps) if np.isfinite(s.sphere_radius)]
        if spheres:
            rows = [kept[i] for i in spheres]
            radius = np.array([steps[i].sphere_radius for i in spheres])
            send(
                self._sphere[j],
                [
                    rr.TimeColumn("frame", sequence=[r.event.frame for r in rows]),
                    rr.TimeColumn("time", duration=[r.event.time for r in rows]),
                ],
                rr.Ellipsoids3D.columns(
                    centers=np.stack([steps[i].sphere_centre for i in spheres]),
                    half_sizes=np.repeat(radius[:, None], 3, axis=1),
                ),
            )
        return _Style(counts, colours, strip_colours, parts)

    def _component_columns(self, j: int, steps, counts: list[int]) -> dict[str, np.ndarray]:
        """Joint j's log-likelihood components of the kept frames: name -> the particles'
        values of every frame, concatenated (float32). A name the joint has had is recorded
        at every later frame, as 0 where a frame's score has no such part (the look-ahead at
        the start frame): the viewer shows an entity's latest value of each component."""
        names = self._components[j]
        for s in steps:
            names += [name for name in s.log_likelihood_components if name not in names]
        out = {}
        for name in names:
            out[name] = np.concatenate(
                [
                    np.asarray(s.log_likelihood_components.get(name, np.zeros(n)), np.float32)
                    for s, n in zip(steps, counts, strict=True)
                ]
            )
        return out

    def _send_best(self, j, steps, starts, parts, every) -> None:
        """The best particle's log-likelihood and its components per frame (the particle the
        lost-frame detector's likelihood rule reads): ``metrics/likelihood/<joint>/total``
        and one series per component (``.../C1/colour``); NaN where no particle scored."""
        send = self.rec.send_columns
        best = np.array([int(np.argmax(s.log_likelihoods)) for s in steps])
        top = np.array([s.log_likelihoods[b] for s, b in zip(steps, best, strict=True)])
        scored = np.isfinite(top)
        send(
            f"{self._likelihood[j]}/total",
            every,
            rr.Scalars.columns(scalars=np.where(scored, top, np.nan)),
        )
        rows = best + starts
        for name, values in parts.items():
            entity = f"{self._likelihood[j]}/{_component_path(name)}"
            if (j, name) not in self._series_logged:
                self._series_logged.add((j, name))
                self.rec.log(
                    entity, rr.SeriesLines(names=[f"{self.joints[j]} {name}"]), static=True
                )
            chosen = np.where(scored, values[rows].astype(np.float64), np.nan)
            send(entity, every, rr.Scalars.columns(scalars=chosen))

    def _send_view(
        self,
        view: CameraView,
        overlays: _Overlays,
        kept: list[_Frame],
        every: list[rr.TimeColumn],
        styles: dict[int, _Style | None],
    ) -> None:
        """One view's 2D overlays of the kept frames: each tracked joint's particles (coloured
        as in 3D) and N rectangles, the estimate; with the shared things, the view's video
        frames and ground truth. Pixels from :func:`view_pixels`."""
        send = self.rec.send_columns
        k = len(self.joints)
        height = self.config.arm_height_for(len(self._views))
        pixels = [view_pixels(r.event, view, height) for r in kept]
        if self.shared:
            blobs = [_view_blob(r.jpeg, view.index) for r in kept]
            rows = [r for r, b in zip(kept, blobs, strict=True) if b is not None]
            if rows:
                send(
                    view.video,
                    _index(rows),
                    rr.EncodedImage.columns(
                        blob=[b for b in blobs if b is not None],
                        media_type=[rr.MediaType.JPEG] * len(rows),
                    ),
                )
            gt, lengths = _ground_truth_rows([p.ground_truth for p in pixels], 2)
            send(
                f"{view.image}/ground_truth",
                every,
                rr.Points2D.columns(positions=gt).partition(lengths),
            )
        send(
            overlays.estimate,
            every,
            rr.Points2D.columns(positions=np.concatenate([p.estimate for p in pixels])).partition(
                [k] * len(kept)
            ),
        )
        for j, style in styles.items():
            if style is None:
                continue
            columns = rr.Points2D.columns(
                positions=np.concatenate([p.particles[j] for p in pixels]),
                colors=style.colours,
            ).partition(style.counts)
            parts = _view_components(style.components, view, len(self._views))
            if parts:
                columns = [*columns, *_components_columns(parts).partition(style.counts)]
            send(overlays.particles[j], every, columns)
            rects = np.concatenate([p.rects[j] for p in pixels])
            send(
                overlays.rects[j],
                every,
                rr.LineStrips2D.columns(
                    strips=_closed_strips(rects), colors=style.strip_colours
                ).partition(style.counts),
            )
        self._send_image_motion(view, overlays, kept, every)

    def _send_image_motion(self, view, overlays, kept, every) -> None:
        """The tracks each kept frame's tracked roots took their image-motion step from in
        this view (``JointStep.image_motion``), one 2-point strip per track, last frame's pixel
        to this frame's; a frame without any clears them. Nothing until a frame has some."""
        tracks = [
            [s.image_motion[view.index] for s in r.event.joints if view.index in s.image_motion]
            for r in kept
        ]
        counts = [sum(len(m) for m in frame) for frame in tracks]
        if not any(counts) and overlays.image_motion not in self._styled:
            return
        if overlays.image_motion not in self._styled:
            self._styled.add(overlays.image_motion)
            self.rec.log(
                overlays.image_motion,
                rr.LineStrips2D.from_fields(radii=[-1.0], colors=[IMAGE_MOTION_COLOUR]),
                static=True,
            )
        strips = np.concatenate([m for frame in tracks for m in frame] or [np.zeros((0, 2, 2))])
        self.rec.send_columns(
            overlays.image_motion,
            every,
            rr.LineStrips2D.columns(strips=_strips(strips)).partition(counts),
        )

    # -- the end -----------------------------------------------------------------------------
    def finish(self, result=None, *, error: BaseException | None = None) -> None:
        """Send what is kept and write the summary (markdown) from a pipeline ``RunResult``."""
        if not self.recording.writable:
            return
        self.flush()
        text = summary_markdown(
            result,
            self.clip,
            self.config,
            root=_root_name(self.root),
            command=self.command or ("(left out: --redact)" if self.redact else ""),
            frames=(self.first_frame, self.last_frame, self.frames),
            error=error,
            digests=self.digests,
            lost=self.lost,
            applied=self.applied,
        )
        self.rec.log(
            self._paths["summary"],
            rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN),
            static=True,
        )
        self._send_result(result, error)
        self.finished = True

    def _send_result(self, result, error: BaseException | None) -> None:
        """The run's frames and metrics as a property (``result``), for ``jcmm-viz inspect``."""
        stopped = error if error is not None else getattr(result, "interrupted", None)
        values: dict[str, Any] = {
            "frames": int(self.frames),
            "first_frame": -1 if self.first_frame is None else int(self.first_frame),
            "last_frame": -1 if self.last_frame is None else int(self.last_frame),
            "interrupted": "" if stopped is None else _stopped(stopped),
        }
        if result is not None:
            metrics = {k: v.as_dict() for k, v in result.metrics.summary().items()}
            values["metrics"] = json.dumps(metrics)
            ms = result.ms_per_frame
            values["ms_tracking"] = float(ms["tracking"])
            values["ms_total"] = float(ms["total"])
            values["background_s"] = float(getattr(result, "background_s", 0.0))
        self.rec.send_property(result_property(_root_name(self.root)), rr.AnyValues(**values))

    def close(self) -> Path | None:
        """Send what is kept; close the recording if this recorder owns it; return its path."""
        try:
            if not self.recording.closed:
                self.flush()
        finally:
            if self._encoder is not None:
                self._encoder.shutdown(wait=True, cancel_futures=True)
                self._encoder = None
            path = self.recording.close() if self._owns else self.recording.path
        return path

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if not self.finished and exc is not None and self.recording.writable:
                self.finish(None, error=exc)
        finally:
            self.close()


def _stopped(exc: BaseException) -> str:
    return "Ctrl-C" if isinstance(exc, KeyboardInterrupt) else f"{type(exc).__name__}: {exc}"


def _synth_block(sidecar: Path) -> dict | None:
    """The sidecar's ``synth`` provenance block (a rendered clip's), or None."""
    try:
        block = json.loads(Path(sidecar).read_text(encoding="utf-8-sig")).get("synth")
    except (OSError, ValueError, AttributeError):
        return None
    return block if isinstance(block, dict) else None


def _clip_schema(sidecar: Path) -> str:
    """``jcmm-clip/1`` or ``jcmm-clip/2`` (the sidecar's ``schema``), or ``humaneva-i`` for a
    HumanEva-I trial read in place (its "sidecar" is the ``.c3d``)."""
    if Path(sidecar).suffix.lower() == ".c3d":
        return HUMANEVA_SCHEMA
    try:
        schema = json.loads(Path(sidecar).read_text(encoding="utf-8-sig")).get("schema")
    except (OSError, ValueError, AttributeError):
        schema = None
    return schema if isinstance(schema, str) else "jcmm-clip/1"


def _file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        while block := stream.read(1 << 20):
            digest.update(block)
    return digest.hexdigest()


#: The archetype of the ``synth`` property's components. The block comes from the sidecar,
#: so its keys are anyone's: Rerun infers a dynamic component's type once per descriptor,
#: and a ``seed`` there that is a string would otherwise make the tracker's ``seed`` unlogged.
SYNTH_ARCHETYPE = "jcmm_viz.Synth"


def _synth_values(block: dict) -> rr.DynamicArchetype:
    """The block whole as JSON (``json``), and its scalar entries one by one for the viewer,
    as text (one type whatever the sidecar holds) in their own archetype
    (:data:`SYNTH_ARCHETYPE`)."""
    flat = {
        k: json.dumps(v) if not isinstance(v, str) else v
        for k, v in block.items()
        if isinstance(v, (str, int, float, bool)) and k != "json" and k.isidentifier()
    }
    return rr.DynamicArchetype(
        archetype=SYNTH_ARCHETYPE, components={"json": json.dumps(block, sort_keys=True), **flat}
    )


class _Frame:
    """A frame kept until the next send: its event, its JPEG (a future, or None) and the
    detector's lost flag per joint."""

    __slots__ = ("event", "jpeg", "lost")

    def __init__(self, event: FrameEvent, jpeg: Future | None, lost: tuple[bool, ...]) -> None:
        self.event = event
        self.jpeg = jpeg
        self.lost = lost


def _encode_jpeg(image: np.ndarray, params: list[int]) -> bytes | None:
    ok, data = cv2.imencode(".jpg", image, params)
    return data.tobytes() if ok else None


def _level_transform(scale: float) -> rr.Transform3D:
    """Draws an image of the pyramid level ``scale`` over the full-size image it was averaged
    down from: level pixel ``(i, j)`` covers full pixels ``[i / s, (i + 1) / s)``."""
    return rr.Transform3D(scale=[1.0 / scale, 1.0 / scale, 1.0])


def _encode_jpegs(images: tuple[np.ndarray, ...], params: list[int]) -> tuple[bytes | None, ...]:
    """One frame's JPEGs, one per view (in view order), encoded on the recorder's worker."""
    return tuple(None if image is None else _encode_jpeg(image, params) for image in images)


def _view_blob(jpeg: Future | None, view: int) -> bytes | None:
    """View ``view``'s JPEG of a kept frame (None: no video, no frame of that view, or it
    could not be encoded)."""
    if jpeg is None:
        return None
    blobs = jpeg.result()
    return blobs[view] if view < len(blobs) else None


def _ground_truth_rows(truths: list, width: int) -> tuple[np.ndarray, list[int]]:
    """The kept frames' ground-truth points (each ``(K, width)``, or None where a frame has
    none) as one ``(M, width)`` column and each frame's row length. A frame without ground
    truth gets an empty row, so that the viewer (latest-at) does not show the last frame's
    points as if they were its own."""
    known = [g for g in truths if g is not None]
    positions = np.concatenate(known) if known else np.zeros((0, width))
    return positions, [0 if g is None else len(g) for g in truths]


def _index(rows: list[_Frame]) -> list[rr.TimeColumn]:
    """The ``frame`` and ``time`` columns of the kept frames ``rows``."""
    return [
        rr.TimeColumn("frame", sequence=[r.event.frame for r in rows]),
        rr.TimeColumn("time", duration=[r.event.time for r in rows]),
    ]


class _Overlays:
    """One root's 2D entities under a view's image: the estimate, per joint the particles and
    the rectangles, and the tracks of a tracked root's image motion."""

    __slots__ = ("estimate", "particles", "rects", "image_motion")

    def __init__(self, image: str, root: str, joints: Sequence[str]) -> None:
        self.estimate = f"{image}/{root}estimate"
        self.particles = [f"{image}/{root}particles/{path_part(j)}" for j in joints]
        self.rects = [f"{image}/{root}rects/{path_part(j)}" for j in joints]
        self.image_motion = f"{image}/{root}image_motion"


class _Style(NamedTuple):
    """A joint's particle colours of the kept frames (its counts per frame): the points',
    the same in 3D and in every view, and the rectangles'."""

    counts: list[int]
    colours: np.ndarray
    strip_colours: np.ndarray
    #: The log-likelihood components, name -> (sum of counts,) float32 (may be empty).
    components: dict[str, np.ndarray]


class ViewPixels(NamedTuple):
    """One frame's 2D overlays in one view: the estimate ``(K, 2)``, the ground truth
    ``(K, 2)`` (NaN where unknown; None without), per joint the particles' pixels ``(N, 2)``
    and rectangles ``(N, 4, 2)``."""

    estimate: np.ndarray
    ground_truth: np.ndarray | None
    particles: tuple[np.ndarray, ...]
    rects: tuple[np.ndarray, ...]


def view_pixels(event: FrameEvent, view: CameraView, arm_height: float) -> ViewPixels:
    """The 2D overlays of ``event`` in ``view``.

    The first view's (``view.index == 0``) are the event's own: ``estimate_px``,
    ``ground_truth_px``, each joint's ``projected`` and ``rects`` (what the tracker scored).
    Any other view's are the event's 3D data projected with the view's camera (NaN behind
    it): the estimate, the ground truth, each joint's ``particles``, and the rectangles from
    the parent's projected estimate to each particle's pixel,
    ``rect_corners(parent_px, particle_px, arm_height)``; a root's are the square patches
    ``rect_corners(uv - (h, 0), uv + (h, 0), 2h)`` with ``h = arm_height``.
    """
    if view.index == 0:
        return ViewPixels(
            event.estimate_px,
            event.ground_truth_px,
            tuple(s.projected for s in event.joints),
            tuple(s.rects for s in event.joints),
        )
    camera = view.camera
    estimate = camera.project(event.estimate)[0]
    ground_truth = None
    if event.ground_truth is not None:
        gt = event.ground_truth
        ground_truth = camera.project(np.nan_to_num(gt, nan=0.0))[0]
        ground_truth[~np.isfinite(gt).all(axis=1)] = np.nan
    h = float(arm_height)
    particles, rects = [], []
    for s in event.joints:
        if not s.n_particles:
            particles.append(np.zeros((0, 2)))
            rects.append(np.zeros((0, 4, 2)))
            continue
        uv = camera.project(s.particles)[0]
        if s.parent < 0:
            corners = rect_corners(uv - (h, 0.0), uv + (h, 0.0), 2.0 * h)
        else:
            corners = rect_corners(np.broadcast_to(estimate[s.parent], uv.shape), uv, h)
        particles.append(uv)
        rects.append(corners)
    return ViewPixels(estimate, ground_truth, tuple(particles), tuple(rects))


def _components_columns(parts: dict[str, np.ndarray]):
    """The ``LogLikelihood`` columns (one component per name) of particles' components."""
    return rr.DynamicArchetype.columns(
        COMPONENTS_ARCHETYPE, components={name: pa.array(v) for name, v in parts.items()}
    )


def _component_path(name: str) -> str:
    """A component's name as entity path parts: ``C1/colour`` -> ``C1/colour`` (escaped)."""
    return "/".join(path_part(part) for part in name.split("/"))


def _view_components(parts: dict[str, np.ndarray], view: CameraView, views: int) -> dict:
    """What a view's 2D particles carry of the components: all of them with one view; with
    several the view's own (``<view>/...``) and those of no view (``lookahead``)."""
    if views == 1:
        return parts
    return {
        name: v
        for name, v in parts.items()
        if "/" not in name or name.split("/", 1)[0] == view.name
    }


_STRIP_TYPE = rr.components.LineStrip2DBatch._ARROW_DATATYPE


def _strips(points: np.ndarray) -> pa.Array:
    """(M, P, 2) -> M strips of P points each as one Arrow array."""
    m, p = points.shape[:2]
    flat = np.ascontiguousarray(points, np.float32).reshape(-1)
    inner = pa.FixedSizeListArray.from_arrays(pa.array(flat), type=_STRIP_TYPE.value_type)
    offsets = pa.array(np.arange(0, p * m + 1, p, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, inner, type=_STRIP_TYPE)


def _closed_strips(rects: np.ndarray) -> pa.Array:
    """(M, 4, 2) corners -> M closed 5-point strips as one Arrow array (no per-strip loop)."""
    return _strips(np.concatenate([rects, rects[:, :1]], axis=1))


# ---------------------------------------------------------------------------------------------
# The summary


def summary_markdown(
    result,
    clip,
    config: TrackerConfig,
    *,
    root: str = "",
    command: str = "",
    frames: tuple[int | None, int | None, int] = (None, None, 0),
    error: BaseException | None = None,
    digests: dict[str, str] | None = None,
    lost: LostDetector | None = None,
    applied: dict | None = None,
) -> str:
    """The recording's summary: Table-1-style metrics, the lost frames (``lost``, else the
    run's detector), timing, config (with what the clip changed in it: ``applied``, by
    default found here), clip, versions."""
    first, last, count = frames
    algorithm = {"jcmm": "JCMMPF", "spf": "SPF"}.get(config.algorithm, config.algorithm)
    title = f"# {clip.title}: {algorithm}" + (f" (`{root}/`)" if root else "")
    span = f"frames {first}–{last}" if first is not None else "no frames"
    lines = [
        title,
        "",
        f"{algorithm}, preset `{config.preset}`, N = {config.particles} particles per joint, "
        f"seed {config.seed}; {span} ({count} recorded of the clip's {clip.frame_count}).",
        "",
    ]
    interrupted = error if error is not None else getattr(result, "interrupted", None)
    if interrupted is not None:
        reason = (
            getattr(interrupted, "name", "Ctrl-C")  # the CLI's Interrupted names its signal
            if isinstance(interrupted, KeyboardInterrupt)
            else f"{type(interrupted).__name__}: {interrupted}"
        )
        lines += [
            f"**Interrupted after {count} frames** ({reason}); the figures cover those frames.",
            "",
        ]
    if result is not None:
        lines += [
            "## Accuracy",
            "",
            "Mean absolute error per axis and its standard deviation (Eqn 14/15), mm; the start "
            "frame is excluded. px: mean reprojection error; lost: 3D error over 100 mm.",
            "",
            format_joint_table_markdown(result.metrics.summary()),
        ]
        ms = result.ms_per_frame
        share = background_share_of_total(getattr(result, "background_s", 0.0))
        lines += [
            "",
            f"Time per frame: {format_value(ms['tracking'], 2)} ms tracking (median), "
            f"{format_value(ms['total'], 2)} ms in all (recording included"
            + (f"; {share}" if share else "")
            + ").",
            "",
        ]
    if lost is None:
        lost = getattr(result, "lost", None)
    if lost is not None:
        lines += [
            "## Lost frames",
            "",
            "Found by the lost-frame detector from the tracker's own evidence, never from the "
            "ground truth (docs/events.md): per joint the frames lost, the first, the rules "
            "that fired and the median ESS.",
            "",
            *format_lost_markdown(lost.summary()),
            "",
        ]
    lines += ["## Tracker configuration", "", "| option | value |", "|---|---|"]
    lines += [f"| {k} | `{v}` |" for k, v in config.as_dict().items()]
    applied = dict(_applied(config, clip) if applied is None else applied)
    if applied:
        reason = applied.pop("reason")
        changed = ", ".join(f"`{k}` `{v}`" for k, v in applied.items())
        lines += ["", f"Applied to this clip, because {reason}: {changed}."]
    digests = _digests(clip) if digests is None else digests
    lines += [
        "",
        "## Clip",
        "",
        "| | |",
        "|---|---|",
        *_video_rows(clip, digests),
        f"| sidecar | `{Path(clip.sidecar_path).name}` |",
        f"| frames | {clip.frame_count} at {clip.fps:g} fps |",
        f"| sidecar SHA-256 | `{digests.get('sidecar', '?')}` |",
        "",
        "## Software",
        "",
        "| | |",
        "|---|---|",
    ]
    lines += [f"| {k} | `{v}` |" for k, v in versions().items()]
    lines += ["", "## Command", "", "```", command or "(unknown)", "```", ""]
    lines += [f"Written {time.strftime('%Y-%m-%d %H:%M:%S %z')}.", ""]
    return "\n".join(lines)


def _video_rows(clip, digests: dict) -> list[str]:
    """The summary's rows of the clip's video, or of each view's with several."""
    if len(clip.views) == 1:
        return [
            f"| video | `{Path(clip.video_path).name}` |",
            f"| video SHA-256 | `{digests.get('video', '?')}` |",
        ]
    views = digests.get("views", {})
    return [
        f"| view {view.name} | `{Path(view.video_path).name}`, SHA-256 `{views.get(view.name, '?')}` |"
        for view in clip.views
    ]


def _applied(config: TrackerConfig, clip) -> dict:
    # The driver's rule (pipeline.applied_changes), imported where it is used, as
    # learn_backgrounds is: an observer does not load the driver to be imported.
    from jcmm_viz.pipeline import applied_changes

    return applied_changes(config, clip)


def _digests(clip) -> dict[str, str]:
    try:
        return clip.sha256()
    except (OSError, JcmmError):
        return {}
