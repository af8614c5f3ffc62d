"""The per-frame answers as CSV (``--trajectory FILE.csv``): an observer, row by row.

One row per tracked frame and joint (skeleton order within a frame), under the header
:data:`HEADER`::

    frame,joint,x_mm,y_mm,z_mm,u_px,v_px,error_mm,ess,lost,lost_reason

``x_mm, y_mm, z_mm`` the joint's estimate (world mm), ``u_px, v_px`` its projection (px,
with the lens distortion), ``error_mm`` the 3D distance to the ground truth (empty where the
clip has none for that joint and frame), ``ess`` the effective sample size of the joint's
weights before resampling (empty for a held root: it has no particles), ``lost`` 1 when the
:class:`~jcmm_viz.lost.LostDetector` marked the joint lost at that frame (0 otherwise; it never
reads the ground truth), ``lost_reason`` its reasons joined with ``+`` (empty when not lost).
The start frame is a row too (its estimate is the given pose: error 0, never lost).

Numbers are written with six decimals (``%.6f``): a nanometre and a micro-pixel, far below
anything the tracker resolves (its errors are tens of mm and a few px), so nothing meaningful
is lost, while the file stays readable and diffable (``repr`` or ``%.17g`` would be exactly
lossless but print ``912.3456789012345`` where ``912.345679`` says the same). Values read
back agree with the event's to within 5e-7. A non-finite value is written empty.

The file is written as every output is (:class:`jcmm_viz.outputs.StreamedText`): a regular
file under a temporary name beside the target (``.NAME.<pid>.<hex>.tmp``), flushed after
every frame, and renamed to the target by :meth:`TrajectoryWriter.close`, which also runs
when the run stops part-way (Ctrl-C, an error): the file then holds every frame processed. A
character device or a FIFO is written straight through. A write that fails (a full disk)
raises :class:`TrajectoryError` naming the file, which stops the run.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from jcmm_viz.errors import JcmmError
from jcmm_viz.events import FrameEvent
from jcmm_viz.lost import LostDetector
from jcmm_viz.outputs import StreamedText

__all__ = ["HEADER", "TrajectoryError", "TrajectoryWriter"]

HEADER = (
    "frame",
    "joint",
    "x_mm",
    "y_mm",
    "z_mm",
    "u_px",
    "v_px",
    "error_mm",
    "ess",
    "lost",
    "lost_reason",
)


class TrajectoryError(JcmmError):
    """The trajectory file cannot be written (one line naming the path)."""


def _number(value: float) -> str:
    value = float(value)
    return f"{value:.6f}" if math.isfinite(value) else ""


class TrajectoryWriter:
    """Write the per-frame CSV of a run (a pipeline observer; see the module docstring).

    ``lost`` is the run's :class:`LostDetector` (share it with ``pipeline.run(..., lost=)``
    so the ``lost`` column and the run's summary agree; calling it twice with an event
    counts it once). An unwritable ``path`` raises :class:`TrajectoryError` at once, before
    anything is tracked. Usable as a context manager: leaving it closes (renames) the file.
    """

    def __init__(self, path: str | os.PathLike, lost: LostDetector) -> None:
        self.path = Path(os.fspath(path))
        self.lost = lost
        self.rows = 0
        self.closed = False
        #: Why writing failed (the run was stopped by it); :meth:`close` raises it again.
        self.failure: str | None = None
        if self.path.is_dir():
            raise TrajectoryError(f"{self.path}: is a directory, not a CSV file")
        parent = self.path.parent if str(self.path.parent) else Path(".")
        if not parent.is_dir():
            why = "is not a directory" if parent.exists() else "does not exist"
            raise TrajectoryError(f"{self.path}: cannot write: {parent} {why}")
        try:
            self._out = StreamedText(self.path)
        except (OSError, ValueError) as exc:
            raise TrajectoryError(f"{self.path}: cannot write ({_why(exc)})") from None
        self._file = self._out.file
        self._csv = csv.writer(self._file, lineterminator="\n")
        try:
            self._write([HEADER])
        except TrajectoryError:  # a full disk already: leave nothing behind
            self.closed = True
            self._out.discard()
            raise

    @property
    def temp_path(self) -> Path | None:
        """The temporary file being written (None when written straight through)."""
        return self._out.temp

    def _write(self, rows) -> None:
        """Write and flush ``rows`` (an interrupted run keeps every frame processed)."""
        try:
            self._csv.writerows(rows)
            self._file.flush()
        except OSError as exc:
            raise self._failed(exc) from None

    def _failed(self, exc: OSError) -> TrajectoryError:
        """Record in :attr:`failure` why writing failed; the error to raise."""
        self.failure = f"{self.path}: cannot write the trajectory ({_why(exc)})"
        return TrajectoryError(self.failure)

    def __call__(self, event: FrameEvent, image=None) -> None:
        if self.closed:
            raise TrajectoryError(f"{self.path}: the trajectory is closed")
        verdict = self.lost(event)
        gt = event.ground_truth
        rows = []
        for step, v in zip(event.joints, verdict.joints, strict=True):
            error = math.nan
            if gt is not None:
                error = float(np.linalg.norm(event.estimate[step.joint] - gt[step.joint]))
            x, y, z = event.estimate[step.joint]
            u, w = event.estimate_px[step.joint]
            rows.append(
                [
                    event.frame,
                    step.name,
                    _number(x),
                    _number(y),
                    _number(z),
                    _number(u),
                    _number(w),
                    _number(error),
                    _number(step.ess) if step.n_particles else "",
                    int(v.lost),
                    v.reason,
                ]
            )
        self._write(rows)
        self.rows += len(rows)

    def close(self) -> Path:
        """Close the file and rename it into place; returns the path. Safe to call twice.
        Raises :class:`TrajectoryError` (the temporary file removed) when a write failed."""
        if self.closed:
            if self.failure:
                raise TrajectoryError(self.failure)
            return self.path
        self.closed = True
        if self.failure:
            self._out.discard()
            raise TrajectoryError(self.failure)
        try:
            self._out.commit()
        except OSError as exc:
            raise self._failed(exc) from None
        return self.path

    def discard(self) -> None:
        """Close the file and remove it: nothing is written under the target's name."""
        if self.closed:
            return
        self.closed = True
        self._out.discard()

    def settle(self) -> None:
        """For a command that ends unexpectedly: keep the rows written (:meth:`close`), or
        remove the file if no frame was written; never raises."""
        try:
            self.close() if self.rows else self.discard()
        except (OSError, JcmmError):
            pass

    def __enter__(self) -> TrajectoryWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def _why(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or str(exc)
