"""What the likelihood sees of a frame besides §3.2's colours: the pyramid level a frame is
scored at, the foreground of a static camera, and the edges along a limb.

* **Pyramid level.** A 1080x1920 frame has 16 times the pixels of a 480x270 one, yet its arm
  is no easier to find: :func:`pyramid_scale` picks the first halving whose longer side is at
  most ``max_image_side``, :func:`downscale` averages the frame down to it (``INTER_AREA``: a
  box filter) and :func:`to_level` maps full-resolution pixels onto it, with ``(0, 0)`` the
  centre of the top-left pixel at both levels: ``u' = (u + 0.5) * s - 0.5``.
* **Foreground.** A static camera sees the same background in every frame, so the per-pixel
  median of frames spread over the clip is the background wherever the person moves on
  (:func:`learn_background`), known where a share of those frames agree with it (the
  ``background_share`` knob; :data:`STABLE_SHARE` without it); a pixel
  whose colour differs from it by more than ``threshold`` in some channel, or where it is
  not known, is foreground.
  :class:`ForegroundBinner` gives every background pixel one extra histogram bin, so the
  colour model of §3.2 learns at frame 0 that a limb holds almost none of it: skin-coloured
  furniture behind the arm stops looking like the arm, in the same kernel pass as the colours.
* **Edges.** :func:`edge_bins` bins each pixel by the direction of its Sobel gradient (or as
  no edge); :func:`edge_alignment` says how much each bin runs along a limb of a given
  normal, for the strips along the limb's borders
  (:meth:`jcmm_viz.scoring.RectangleLikelihood`'s ``edges`` part).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from typing import TYPE_CHECKING, NamedTuple

import cv2
import numpy as np

if TYPE_CHECKING:
    from jcmm_viz.likelihood import ColourBinner

__all__ = [
    "pyramid_scale",
    "downscale",
    "to_level",
    "from_level",
    "at_level",
    "level_of",
    "learn_background",
    "median_frame",
    "Background",
    "ForegroundBinner",
    "sample_indices",
]


def pyramid_scale(image_size: tuple[int, int], max_side: int) -> float:
    """``1 / 2^k`` for the smallest ``k >= 0`` with ``max(image_size) / 2^k <= max_side``;
    1 when ``max_side`` is 0 (always full resolution)."""
    if max_side < 0:
        raise ValueError(f"max_side must be >= 0, got {max_side}")
    side = max(int(v) for v in image_size)
    scale = 1.0
    if max_side == 0:
        return scale
    while side * scale > max_side and side * scale >= 2:
        scale *= 0.5
    return scale


def level_size(image_size: tuple[int, int], scale: float) -> tuple[int, int]:
    """``(width, height)`` of an image of ``image_size`` at ``scale``."""
    width, height = (int(v) for v in image_size)
    return max(1, int(round(width * scale))), max(1, int(round(height * scale)))


def downscale(bgr: np.ndarray, scale: float) -> np.ndarray:
    """``bgr`` ``(H, W, 3)`` averaged down to ``scale`` (itself when ``scale`` is 1)."""
    if scale == 1.0:
        return bgr
    height, width = bgr.shape[:2]
    return cv2.resize(bgr, level_size((width, height), scale), interpolation=cv2.INTER_AREA)


def level_of(size: tuple[int, int], image_size: tuple[int, int], scale: float) -> bool | None:
    """Whether an image of ``size`` ``(width, height)``, of a camera of ``image_size``, is at
    the level of ``scale`` already (True), at the camera's full size (False), or neither
    (None). At scale 1 the two are one: True."""
    size = tuple(int(v) for v in size)
    if size == level_size(image_size, scale):
        return True
    if size == tuple(int(v) for v in image_size):
        return False
    return None


def at_level(bgr: np.ndarray, image_size: tuple[int, int], scale: float) -> np.ndarray:
    """A frame of a camera of ``image_size`` ``(width, height)`` at the level of ``scale``:
    averaged down (:func:`downscale`) when it is of the camera's full size, itself when it is
    already of the level's (a frame the background pass kept, ``pipeline.background_pass``).
    ValueError for any other size (:func:`level_of`)."""
    height, width = bgr.shape[:2]
    already = level_of((width, height), image_size, scale)
    if already is None:
        full_w, full_h = (int(v) for v in image_size)
        level_w, level_h = level_size(image_size, scale)
        raise ValueError(
            f"a {width}x{height} frame is neither the camera's {full_w}x{full_h} nor its "
            f"scoring level's {level_w}x{level_h}"
        )
    return bgr if already else downscale(bgr, scale)


def to_level(uv: np.ndarray, scale: float) -> np.ndarray:
    """Full-resolution pixels ``(..., 2)`` on the level of ``scale``: ``(uv + 0.5) * s - 0.5``
    (the pixel centres of both levels at integers); ``uv`` itself when ``scale`` is 1."""
    if scale == 1.0:
        return uv
    return (np.asarray(uv, np.float64) + 0.5) * scale - 0.5


def from_level(uv: np.ndarray, scale: float) -> np.ndarray:
    """The inverse of :func:`to_level`: pixels ``(..., 2)`` of the level of ``scale`` at full
    resolution, ``(uv + 0.5) / s - 0.5``."""
    if scale == 1.0:
        return uv
    return (np.asarray(uv, np.float64) + 0.5) / scale - 0.5


def sample_indices(frame_count: int, count: int) -> tuple[int, ...]:
    """``count`` frame indices spread evenly over ``[0, frame_count)`` (all when fewer)."""
    if frame_count <= 0 or count <= 0:
        return ()
    if frame_count <= count:
        return tuple(range(frame_count))
    return tuple(int(i) for i in np.round(np.linspace(0, frame_count - 1, count)).astype(int))


#: A pixel is known background when at least this share of the sampled frames agree with
#: their median there: where the arm rests for most of the clip, the median is the arm.
STABLE_SHARE = 0.75


class Background(NamedTuple):
    """A static camera's background: ``image`` ``(H, W, 3)`` uint8 BGR and ``known``
    ``(H, W)`` bool, False where it is not known (no pixel is background there)."""

    image: np.ndarray
    known: np.ndarray

    @classmethod
    def of_image(cls, image: np.ndarray) -> Background:
        """A background image given whole (e.g. HumanEva-I's): known everywhere."""
        image = np.ascontiguousarray(image)
        return cls(image, np.ones(image.shape[:2], bool))

    def foreground_in(
        self, bgr: np.ndarray, window: tuple[int, int, int, int], threshold: float
    ) -> np.ndarray:
        """``(y1 - y0, x1 - x0)`` bool: the pixels ``x0 <= u < x1``, ``y0 <= v < y1`` of
        ``bgr`` (as large as :attr:`image`; ``window = (x0, y0, x1, y1)``, inside it) that are
        not this background: a channel differs from it by more than ``threshold``, or it is
        not known there."""
        x0, y0, x1, y1 = (int(c) for c in window)
        known = self.known[y0:y1, x0:x1]
        if not known.size:
            return np.zeros(known.shape, bool)
        diff = cv2.absdiff(bgr[y0:y1, x0:x1], self.image[y0:y1, x0:x1])
        b, g, r = cv2.split(diff)
        return ~known | (cv2.max(cv2.max(b, g), r) > threshold)

    def scaled(self, scale: float) -> Background:
        """At the pyramid level ``scale``: the image averaged down, known where all of it was."""
        if scale == 1.0:
            return self
        image = downscale(self.image, scale)
        known = downscale(self.known.astype(np.uint8) * 255, scale) == 255
        return Background(image, known)


def _frames(frames: Iterable[np.ndarray]) -> list[np.ndarray]:
    arrays = [np.asarray(f) for f in frames]
    if not arrays:
        raise ValueError("expected one or more (H, W, 3) uint8 BGR frames of one size, got none")
    shapes = {a.shape for a in arrays}
    if len(shapes) > 1:
        raise ValueError(f"the frames must be of one size, got shapes {sorted(shapes)}")
    first = arrays[0]
    if first.ndim != 3 or first.shape[-1] != 3 or any(a.dtype != np.uint8 for a in arrays):
        dtypes = sorted({str(a.dtype) for a in arrays})
        raise ValueError(
            f"expected (H, W, 3) uint8 BGR frames, got {'/'.join(dtypes)} frames of shape "
            f"{first.shape}"
        )
    return [np.ascontiguousarray(a) for a in arrays]


#: Up to this many frames the median is taken by a selection network of ``cv2.min`` and
#: ``cv2.max`` over whole images (25 frames: 202 of them, 13x a partition); more, by
#: ``np.partition``. Both give the same bits.
NETWORK_MAX_FRAMES = 64


def _batcher_pairs(size: int) -> list[tuple[int, int]]:
    """The comparators ``(i, j)``, ``i < j``, of Batcher's odd-even merge sort on ``size``
    wires (a power of two), in the order they apply: afterwards wire ``i`` holds the
    ``i``-th smallest input."""
    pairs = []
    p = 1
    while p < size:
        k = p
        while k >= 1:
            for j in range(k % p, size - k, 2 * k):
                for i in range(min(k, size - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p):
                        pairs.append((i + j, i + j + k))
            k //= 2
        p *= 2
    return pairs


@functools.cache
def _selection_network(count: int) -> tuple[tuple[tuple[int, int, bool, bool], ...], int]:
    """The lower median of ``count`` inputs by Batcher's network on the next power of two,
    pruned to what the median needs: ``(comparators, out)``, each comparator ``(a, b,
    keep_min, keep_max)`` setting input slot ``a`` to ``min`` and ``b`` to ``max`` of the two
    (only what is kept), the median left in slot ``out``. The padding wires hold less than
    any input, so their comparators are only a relabelling, done here."""
    size = 1 << max(0, (count - 1).bit_length())
    pad = size - count  # padding first: the median is wire pad + (count - 1) // 2
    needed = {pad + (count - 1) // 2}
    pruned = []
    for i, j in reversed(_batcher_pairs(size)):
        keep_min, keep_max = i in needed, j in needed
        if keep_min or keep_max:
            pruned.append((i, j, keep_min, keep_max))
            needed |= {i, j}
    slot = [None] * pad + list(range(count))  # a wire's input slot; None: padding
    comparators = []
    for i, j, keep_min, keep_max in reversed(pruned):
        if slot[i] is not None and slot[j] is not None:
            comparators.append((slot[i], slot[j], keep_min, keep_max))
        elif slot[j] is None:  # min(pad, x) = pad, max(pad, x) = x: they trade places
            slot[i], slot[j] = slot[j], slot[i]
    return tuple(comparators), slot[pad + (count - 1) // 2]


def _median(frames: list[np.ndarray]) -> np.ndarray:
    # The lower median of an even count, so the result is one of the frames' values exactly.
    k = (len(frames) - 1) // 2
    if len(frames) > NETWORK_MAX_FRAMES:
        # a partition puts it in place as a full sort would, in a third less time
        return np.ascontiguousarray(np.partition(np.stack(frames), k, axis=0)[k])
    comparators, out = _selection_network(len(frames))
    slots: list[np.ndarray | None] = list(frames)
    for a, b, keep_min, keep_max in comparators:
        low, high = slots[a], slots[b]
        slots[a] = cv2.min(low, high) if keep_min else None
        slots[b] = cv2.max(low, high) if keep_max else None
    median = slots[out]
    return median.copy() if any(median is f for f in frames) else median


def median_frame(frames: Iterable[np.ndarray]) -> np.ndarray:
    """The per-pixel, per-channel median of BGR ``frames`` (``(H, W, 3)`` uint8, one size):
    the lower median of an even count, so every value is one of the frames' own."""
    return _median(_frames(frames))


def learn_background(
    frames: Iterable[np.ndarray], threshold: float, stable_share: float = STABLE_SHARE
) -> Background:
    """The background of a static camera from BGR ``frames`` (all one size): their per-pixel
    median (:func:`median_frame`), known where at least ``stable_share`` of the frames are
    within ``threshold`` of it in every channel (elsewhere the person stayed too long for
    the median to be trusted). A lower share knows more of the scene, and takes for
    background what rested that long: on the real footage 0.3 knows 98-99.5% of each view
    against 91-95% at 0.75, and tracks better (docs/real-footage-experiments.md)."""
    if not 0.0 < stable_share <= 1.0:
        raise ValueError(f"stable_share must be in (0, 1], got {stable_share}")
    frames = _frames(frames)
    median = _median(frames)
    near = np.zeros(median.shape[:2], np.int32)
    for frame in frames:
        # |frame - median| in uint8 (exact), its largest channel: 15x numpy's int16 detour.
        b, g, r = cv2.split(cv2.absdiff(frame, median))
        near += cv2.max(cv2.max(b, g), r) <= threshold
    return Background(median, near >= stable_share * len(frames))


class ForegroundBinner:
    """A :class:`~jcmm_viz.likelihood.ColourBinner` whose background pixels share one more
    bin, the last (``n_bins - 1``): a pixel is background when each of its channels is
    within ``threshold`` of the ``background`` image's (the median is already free of
    noise; the frame is averaged down to the scoring level before).

    :meth:`frame` marks the background pixels first and leaves the rest to the kernel's
    on-demand binning; :meth:`__call__` bins a whole frame (the numpy backend), the same bins.
    """

    def __init__(self, colour: ColourBinner, background: Background, threshold: float):
        image, known = (np.ascontiguousarray(a) for a in background)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError("the background must be an (H, W, 3) uint8 BGR image")
        if known.shape != image.shape[:2] or known.dtype != bool:
            raise ValueError("the background's known mask must be (H, W) bool")
        if not threshold > 0:
            raise ValueError(f"the foreground threshold must be > 0, got {threshold}")
        self.colour = colour
        for array in (image, known):
            array.flags.writeable = False
        self._background = Background(image, known)
        self.threshold = int(threshold)

    @property
    def background(self) -> np.ndarray:
        """``(H, W, 3)`` uint8 BGR, read-only: the background image."""
        return self._background.image

    @property
    def known(self) -> np.ndarray:
        """``(H, W)`` bool, read-only: where the background is known."""
        return self._background.known

    @property
    def n_bins(self) -> int:
        return self.colour.n_bins + 1

    @property
    def background_bin(self) -> int:
        return self.colour.n_bins

    @property
    def tables(self):
        return self.colour.tables

    def _check(self, bgr: np.ndarray) -> None:
        if bgr.shape != self.background.shape:
            raise ValueError(
                f"a {bgr.shape[1]}x{bgr.shape[0]} frame against a "
                f"{self.background.shape[1]}x{self.background.shape[0]} background"
            )

    def foreground(self, bgr: np.ndarray) -> np.ndarray:
        """``(H, W)`` bool: the pixels of ``bgr`` that are not the background."""
        height, width = self.known.shape
        return self.foreground_in(bgr, (0, 0, width, height))

    def foreground_in(self, bgr: np.ndarray, window: tuple[int, int, int, int]) -> np.ndarray:
        """:meth:`foreground` of the pixels ``x0 <= u < x1``, ``y0 <= v < y1`` of ``bgr`` only
        (``window = (x0, y0, x1, y1)``, inside the image): ``(y1 - y0, x1 - x0)`` bool."""
        self._check(bgr)
        x0, y0, x1, y1 = (int(c) for c in window)
        height, width = self.known.shape
        if not (0 <= x0 <= x1 <= width and 0 <= y0 <= y1 <= height):
            raise ValueError(f"window {window} is not inside the {width}x{height} image")
        return self._background.foreground_in(bgr, (x0, y0, x1, y1), self.threshold)

    def __call__(self, bgr: np.ndarray) -> np.ndarray:
        """``(H, W, 3)`` uint8 BGR -> ``(H, W)`` int64 bins, background pixels in the last."""
        bins = self.colour(bgr).astype(np.int64)
        bins[~self.foreground(bgr)] = self.background_bin
        return bins

    def frame(self, bgr: np.ndarray, cache=None):
        """The frame's bins for the kernel, each pixel binned on demand, the background test
        first (a :class:`~jcmm_viz.likelihood.FrameBins`): only the pixels a rectangle
        reaches are compared with the background."""
        from jcmm_viz.likelihood import BackgroundTest, FrameBins

        self._check(bgr)
        test = BackgroundTest(self.background, self.known, self.threshold, self.background_bin)
        return FrameBins(self, bgr, cache, test)


# ----------------------------------------------------------------------------- edges

#: Orientation bins of an edge pixel's gradient (undirected, over 180 degrees); one more bin
#: holds the pixels without an edge.
EDGE_ORIENTATIONS = 8
#: Thickness (px at the scoring level) of the strips along a limb's borders.
EDGE_STRIP_PX = 3.0


def edge_bins(bgr: np.ndarray, threshold: float) -> np.ndarray:
    """``(H, W)`` int64 edge bins of a BGR frame: a pixel whose 3x3 Sobel gradient of the
    grey image is at least ``threshold`` long gets the bin of its direction, ``0 ..
    EDGE_ORIENTATIONS - 1`` over 180 degrees (the nearest multiple of ``180 / O``, modulo
    180); every other pixel the last bin."""
    return _grey_edge_bins(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), threshold)


def _grey_edge_bins(grey: np.ndarray, threshold: float) -> np.ndarray:
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    magnitude, angle = cv2.cartToPolar(gx, gy)  # angle in [0, 2 pi), float32
    # round(angle / (pi / O)) over the whole turn (saturating at 16 < 255), folded onto the
    # half turn (O a power of 2): bin k is centred on k pi / O
    turn = cv2.convertScaleAbs(angle, alpha=EDGE_ORIENTATIONS / np.pi)
    orientation = cv2.bitwise_and(turn, EDGE_ORIENTATIONS - 1)
    orientation[magnitude < threshold] = EDGE_ORIENTATIONS
    return orientation.astype(np.int64)


class LazyEdgeBins:
    """A frame's :func:`edge_bins`, worked out only where they are asked for: tiles of
    :attr:`TILE` px, each the first time a window touches it (:meth:`covering`). A limb's
    strips cover a few percent of a 540x960 frame, and the whole frame's bins cost about as
    much as scoring every strip. Each tile is binned with a pixel of the frame around it,
    so its bins are the whole frame's, bit for bit (3x3 Sobel; the frame's own border is
    reflected as there)."""

    TILE = 64

    def __init__(self, bgr: np.ndarray, threshold: float):
        self.grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        self.threshold = float(threshold)
        height, width = self.grey.shape
        #: ``(H, W)`` int64; only the tiles :meth:`covering` has worked out are the frame's.
        self.bins = np.full((height, width), EDGE_ORIENTATIONS, np.int64)
        rows, cols = -(-height // self.TILE), -(-width // self.TILE)
        self._done = np.zeros((rows, cols), bool)

    @property
    def shape(self) -> tuple[int, int]:
        return self.grey.shape

    def covering(self, x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
        """:attr:`bins`, worked out at least over the pixels ``x0 <= x <= x1``, ``y0 <= y <=
        y1`` (clipped to the frame; an empty or non-finite window works out nothing)."""
        height, width = self.grey.shape
        if not all(np.isfinite(v) for v in (x0, y0, x1, y1)):
            return self.bins
        c0, c1 = (
            int(np.clip(np.floor(v / self.TILE), 0, self._done.shape[1] - 1)) for v in (x0, x1)
        )
        r0, r1 = (
            int(np.clip(np.floor(v / self.TILE), 0, self._done.shape[0] - 1)) for v in (y0, y1)
        )
        if x1 < 0 or y1 < 0 or x0 >= width or y0 >= height or c1 < c0 or r1 < r0:
            return self.bins
        missing = ~self._done[r0 : r1 + 1, c0 : c1 + 1]
        if not missing.any():
            return self.bins
        rows, cols = np.nonzero(missing)
        r0, r1, c0, c1 = r0 + rows.min(), r0 + rows.max(), c0 + cols.min(), c0 + cols.max()
        top, left = r0 * self.TILE, c0 * self.TILE
        bottom, right = min(height, (r1 + 1) * self.TILE), min(width, (c1 + 1) * self.TILE)
        # one pixel more on each side (where the frame has it) for the Sobel neighbourhood
        ty, tx = max(0, top - 1), max(0, left - 1)
        by, bx = min(height, bottom + 1), min(width, right + 1)
        block = _grey_edge_bins(self.grey[ty:by, tx:bx], self.threshold)
        self.bins[top:bottom, left:right] = block[top - ty : bottom - ty, left - tx : right - tx]
        self._done[r0 : r1 + 1, c0 : c1 + 1] = True
        return self.bins


def edge_alignment(normals: np.ndarray) -> np.ndarray:
    """``(M, EDGE_ORIENTATIONS + 1)``: how much an edge of each orientation bin runs along a
    limb of unit normal ``normals`` ``(M, 2)``: ``|cos|`` between the bin's gradient
    direction (its centre, ``k pi / O``) and the normal; 0 for the no-edge bin. A limb's
    border has its gradient across the limb, along the normal."""
    centres = np.arange(EDGE_ORIENTATIONS) * (np.pi / EDGE_ORIENTATIONS)
    directions = np.stack([np.cos(centres), np.sin(centres)], axis=1)  # (O, 2)
    out = np.zeros((len(normals), EDGE_ORIENTATIONS + 1))
    out[:, :EDGE_ORIENTATIONS] = np.abs(normals @ directions.T)
    return out
