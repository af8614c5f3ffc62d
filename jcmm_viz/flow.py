"""The image motion of the body around a joint, and the 3D step it implies.

A tracked root (the shoulder) has almost no evidence of its own in §3.2's rectangles: on the
real footage its score is nearly all its children's look-ahead, so whatever skin an upper arm
can reach pulls it (docs/real-footage.md). What does say where the body went is how its pixels
moved. This module measures that, with nothing learnt:

* :func:`region_motion`: in one view, corners (Shi-Tomasi) inside a disc around a pixel of
  the previous frame, whose whole tracking window is on the foreground when a test is given
  (a corner on the silhouette's border is half static background, and its track lags the
  body), tracked into the current frame by pyramidal Lucas-Kanade and kept where tracking
  them back lands within :data:`FORWARD_BACKWARD_PX` of where they started. The region's
  motion is that of the disc's centre under the similarity (rotation, uniform scale,
  translation) that best fits the kept tracks by least median of squares: up to half of
  them may be on something else (the moving arm, a shadow), and a region that turns moves
  its centre differently from the average of its corners. Measured on the real footage
  against the reference's shoulder, the median of the tracks saw 0.48 of its motion, with
  the border corners left out 0.60, the centre's similarity 0.67-0.71.
* :func:`step_from_motions`: the 3D step ``dx`` whose image motion ``J_v dx`` (each view's
  :meth:`~jcmm_viz.camera.Camera.projection_jacobian` at the joint) best fits the views'
  region motions, by least squares. With two views or more depth is seen; with one, the
  step has no part along the view's ray (the least-norm solution).

Pixels are ``(u, v)`` with ``(0, 0)`` the centre of the top-left pixel, at whatever level the
frames are given (the caller converts). Everything is deterministic: OpenCV's corner detector
and tracker give the same bits for the same frames.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import cv2
import numpy as np

__all__ = [
    "RegionMotion",
    "region_motion",
    "step_from_motions",
    "MAX_CORNERS",
    "MIN_TRACKS",
    "FORWARD_BACKWARD_PX",
]

#: Corners sought per region (the strongest first).
MAX_CORNERS = 80
#: Fewer kept tracks than this and a region has no motion.
MIN_TRACKS = 5
#: A track is kept when tracking it back lands this close (px) to where it started.
FORWARD_BACKWARD_PX = 1.0
#: Corners are at least this far apart (px), and weaker than this share of the strongest
#: are not corners.
MIN_CORNER_DISTANCE_PX = 3
CORNER_QUALITY = 0.01
#: Lucas-Kanade's window (px) and pyramid levels (3: motions of tens of pixels).
LK_WINDOW_PX = 15
LK_LEVELS = 3
_LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
#: The frames are cropped to the disc and this much around it (px): a track may leave the
#: disc, not the crop.
CROP_MARGIN_PX = 32


class RegionMotion(NamedTuple):
    """One view's motion of a region: ``shift`` ``(2,)`` px (NaN when it has none), and the
    kept tracks, from ``starts`` ``(M, 2)`` in the previous frame to ``ends`` in the current
    one (for display)."""

    shift: np.ndarray
    starts: np.ndarray
    ends: np.ndarray

    @property
    def found(self) -> bool:
        return bool(np.isfinite(self.shift).all())

    @classmethod
    def none(cls, starts: np.ndarray | None = None, ends: np.ndarray | None = None):
        """No motion (``shift`` NaN), with the tracks that were kept, if any."""
        empty = np.zeros((0, 2))
        return cls(
            np.full(2, np.nan),
            empty if starts is None else starts,
            empty if ends is None else ends,
        )


#: The structuring element that keeps a corner only where its whole window is foreground.
_WINDOW = np.ones((LK_WINDOW_PX, LK_WINDOW_PX), np.uint8)


def _grey(image: np.ndarray) -> np.ndarray:
    if image.ndim == 2:
        return np.ascontiguousarray(image)
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def region_motion(
    previous: np.ndarray,
    current: np.ndarray,
    centre: np.ndarray,
    radius: float,
    *,
    foreground: Callable[[np.ndarray], np.ndarray] | None = None,
    moving_px: float = 0.0,
) -> RegionMotion:
    """How the pixels within ``radius`` px of ``centre`` ``(2,)`` in ``previous`` moved in
    ``current`` (both ``(H, W, 3)`` BGR or ``(H, W)`` grey uint8 of one size).

    ``foreground(window)``: ``(x0, y0, x1, y1)`` -> ``(y1 - y0, x1 - x0)`` bool, the pixels of
    ``previous`` in that window that are the body (a static background does not move, and
    would pull the motion to zero); None: every pixel. ``moving_px`` > 0: where the
    foreground leaves fewer than :data:`MIN_TRACKS` tracks, the disc's tracks are taken
    without it, keeping those that moved at least ``moving_px`` px (a static background's
    do not): a background learnt from the clip holds the body wherever it rested, and there
    the test finds no body at all. No motion (``shift`` NaN) when the disc leaves the image,
    or fewer than :data:`MIN_TRACKS` tracks are kept.
    """
    if previous.shape != current.shape:
        raise ValueError(f"frames of two sizes: {previous.shape} and {current.shape}")
    centre = np.asarray(centre, np.float64)
    if centre.shape != (2,):
        raise ValueError(f"centre must be (2,), got {centre.shape}")
    if not (np.isfinite(moving_px) and moving_px >= 0):
        raise ValueError(f"moving_px must be a number >= 0, got {moving_px}")
    if not (np.isfinite(centre).all() and np.isfinite(radius) and radius > 0):
        return RegionMotion.none()
    height, width = previous.shape[:2]
    reach = radius + CROP_MARGIN_PX
    x0, y0 = (max(0, int(np.floor(c - reach))) for c in centre)
    x1 = min(width, int(np.ceil(centre[0] + reach)) + 1)
    y1 = min(height, int(np.ceil(centre[1] + reach)) + 1)
    if x1 - x0 < LK_WINDOW_PX or y1 - y0 < LK_WINDOW_PX:
        return RegionMotion.none()
    before = _grey(previous[y0:y1, x0:x1])
    after = _grey(current[y0:y1, x0:x1])
    disc = np.zeros(before.shape, np.uint8)
    cx, cy = (int(round(c)) for c in centre - (x0, y0))
    cv2.circle(disc, (cx, cy), int(round(radius)), 255, -1)
    mask = disc
    if foreground is not None:
        # A corner's whole window on the body: one on the silhouette's border is half
        # static background, and its track lags the body's.
        body = np.asarray(foreground((x0, y0, x1, y1)), bool).astype(np.uint8) * 255
        mask = disc & cv2.erode(body, _WINDOW)
    starts, ends = _tracks(before, after, mask)
    if len(starts) < MIN_TRACKS and foreground is not None and moving_px > 0:
        starts, ends = _tracks(before, after, disc)
        moved = np.linalg.norm(ends - starts, axis=1) >= moving_px
        starts, ends = starts[moved], ends[moved]
    starts, ends = starts + (x0, y0), ends + (x0, y0)
    if len(starts) < MIN_TRACKS:
        return RegionMotion.none(starts, ends)
    similarity, _ = cv2.estimateAffinePartial2D(starts, ends, method=cv2.LMEDS)
    if similarity is None:  # degenerate tracks (all on a line): their median motion
        return RegionMotion(np.median(ends - starts, axis=0), starts, ends)
    return RegionMotion(similarity[:, :2] @ centre + similarity[:, 2] - centre, starts, ends)


def _tracks(
    before: np.ndarray, after: np.ndarray, mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(starts, ends)`` ``(T, 2)`` float64 in the crop's pixels: the corners of ``before``
    within ``mask`` tracked into ``after`` and back to within :data:`FORWARD_BACKWARD_PX`
    (none when fewer than :data:`MIN_TRACKS` corners are found)."""
    empty = np.zeros((0, 2))
    corners = cv2.goodFeaturesToTrack(
        before, MAX_CORNERS, CORNER_QUALITY, MIN_CORNER_DISTANCE_PX, mask=mask
    )
    if corners is None or len(corners) < MIN_TRACKS:
        return empty, empty
    corners = np.ascontiguousarray(corners, np.float32).reshape(-1, 1, 2)
    lk = dict(winSize=(LK_WINDOW_PX, LK_WINDOW_PX), maxLevel=LK_LEVELS, criteria=_LK_CRITERIA)
    ahead, status, _ = cv2.calcOpticalFlowPyrLK(before, after, corners, None, **lk)
    back, status_back, _ = cv2.calcOpticalFlowPyrLK(after, before, ahead, None, **lk)
    returned = np.linalg.norm((back - corners).reshape(-1, 2), axis=1)
    kept = (status.ravel() == 1) & (status_back.ravel() == 1) & (returned < FORWARD_BACKWARD_PX)
    starts = corners.reshape(-1, 2)[kept].astype(np.float64)
    return starts, ahead.reshape(-1, 2)[kept].astype(np.float64)


def step_from_motions(jacobians: Sequence[np.ndarray], shifts: Sequence[np.ndarray]) -> np.ndarray:
    """The 3D step ``(3,)`` whose image motions ``J_v @ dx`` best fit ``shifts`` (least
    squares over the views): ``jacobians`` ``(V, 2, 3)``, px per mm, and ``shifts`` ``(V, 2)``
    px, the views with a motion only. NaN without a view. One view gives the step across its
    ray (its depth is not seen); two or more give the whole step."""
    jacobians = np.asarray(jacobians, np.float64).reshape(-1, 2, 3)
    shifts = np.asarray(shifts, np.float64).reshape(-1, 2)
    if len(jacobians) != len(shifts):
        raise ValueError(f"{len(jacobians)} jacobians for {len(shifts)} shifts")
    usable = np.isfinite(jacobians).all(axis=(1, 2)) & np.isfinite(shifts).all(axis=1)
    if not usable.any():
        return np.full(3, np.nan)
    a = jacobians[usable].reshape(-1, 3)
    b = shifts[usable].reshape(-1)
    return np.linalg.lstsq(a, b, rcond=None)[0]
