"""Section 3.2: the weighted colour histogram of the rectangle between two projected joints.

A *rectangle* runs from the projected parent ``a`` to the projected joint ``b`` (length
``|b - a|``, the paper's target area) and is ``arm_height`` pixels high. A pixel belongs to it
when its centre does: with ``d`` the unit direction ``a -> b`` and ``n = (-d_y, d_x)``,

    s = (p - a) . d,   q = (p - a) . n,   inside  <=>  0 <= s <= L  and  |q| <= h,

``h = arm_height / 2``. Its colour bin is counted with the Epanechnikov weight across the
limb, ``k = 1 - (q / h)^2`` (pixels on the bone's axis count most, its edges least), and
uniformly along it: a kernel along the length too would make the far end, the part that
locates the joint, count for nothing. Histograms are normalised to sum to 1 and compared with
the Bhattacharyya coefficient ``BC = sum_k sqrt(p_k q_k)``.

Two interchangeable implementations compute the coefficients for M rectangles at once: a
Numba kernel (the hot path, compiled once and cached on disk) and a plain numpy one that
enumerates the same pixels row by row; tests check they agree with each other and with a naive
per-pixel loop.

What the module owns: the colour binning (:class:`ColourBinner`, a value whose look-up
:class:`BinTables` are fixed when it is built); a frame's bins computed on demand
(:class:`FrameBins`) in reusable buffers, the only mutable data here, held by a
:class:`BinCache` that whoever bins frame after frame owns (each :class:`AppearanceModel` has
its own); the rectangles' geometry and histograms; the appearance model. Importing it builds
constant tables and nothing else: numba's thread settings are applied by
:func:`jcmm_viz.threads.configure_threads`, which :func:`rect_histograms` calls before it
first shares rectangles among threads.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import operator
import threading
from dataclasses import dataclass, field
from typing import NamedTuple

import cv2
import numpy as np

from jcmm_viz.cues import ForegroundBinner, downscale
from jcmm_viz.threads import configure_threads, numba_cache_fallback

__all__ = [
    "BinTables",
    "BinCache",
    "ColourBinner",
    "FrameBins",
    "BackgroundTest",
    "AppearanceModel",
    "rect_corners",
    "rect_histograms",
    "bhattacharyya",
    "HAVE_NUMBA",
]

numba_cache_fallback()  # before numba reads its configuration
try:  # pragma: no cover - exercised when numba is installed (it is a core dependency)
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    numba = None
    HAVE_NUMBA = False

#: Rectangles shorter than this (px) are treated as this long, along +u.
MIN_RECT_LENGTH = 1.0


# ----------------------------------------------------------------------------- colour bins


class BinTables(NamedTuple):
    """A binner's look-up tables, built once with it, read-only, in the order the numba kernel
    takes them. They alone decide a pixel's bin (:func:`_opencv_bins`)."""

    #: 0: rgb. 1: hsv, the kernel bins pixels itself (OpenCV's 8-bit BGR -> HSV, replicated
    #: exactly). 2: hsv, but the replica disagrees with this OpenCV: a frame is binned whole.
    mode: int
    rgb_lut: np.ndarray  # (3, 256) int32 per-channel tables; their sum is a (B, G, R)'s bin
    hsv_lut: np.ndarray  # (180, 256, 64) int32 (hue, saturation, value >> 2) -> bin; rgb: 1x1x1
    sdiv: np.ndarray  # (256,) int64: OpenCV's saturation division table
    hdiv: np.ndarray  # (256,) int64: OpenCV's hue division table


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def _hsv_div_tables() -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's 8-bit HSV division tables (hsv_shift 12, hue range 180)."""
    i = np.arange(1, 256, dtype=np.float64)
    sdiv = np.zeros(256, np.int64)
    hdiv = np.zeros(256, np.int64)
    sdiv[1:] = np.rint((255 << 12) / i)  # cvRound: half to even, like np.rint
    hdiv[1:] = np.rint((180 << 12) / (6.0 * i))
    return _read_only(sdiv), _read_only(hdiv)


_HSV_DIV = _hsv_div_tables()
#: The hsv table of an rgb binner, never read.
_NO_HSV = _read_only(np.zeros((1, 1, 1), np.int32))


def _rgb_lut(bins: int) -> np.ndarray:
    q = (np.arange(256) * bins) // 256
    return _read_only(np.stack([q * bins**2, q * bins, q]).astype(np.int32))


def _hsv_lut(hs_bins, v_bins, min_saturation, min_value) -> np.ndarray:
    nh, ns = hs_bins
    nv = max(v_bins, 1)
    h = np.arange(180)[:, None, None]
    s = np.arange(256)[None, :, None]
    v = (np.arange(64) * 4 + 2)[None, None, :]
    hbin = (h * nh) // 180
    s_span = 256 - min_saturation
    sbin = np.clip(((s - min_saturation) * ns) // s_span, 0, ns - 1)
    coloured = hbin * ns + sbin
    grey = nh * ns + np.minimum((v * nv) // 256, nv - 1)
    is_grey = (s < min_saturation) | (v < min_value)
    return _read_only(np.where(is_grey, grey, coloured).astype(np.int32))


@functools.cache
def _bin_tables(colour_space, rgb_bins, hs_bins, v_bins, min_saturation, min_value) -> BinTables:
    # Read-only, so every binner of the same parameters shares them: a run builds one binner
    # per view, and an hsv table takes 40 ms.
    rgb = _rgb_lut(rgb_bins)
    if colour_space == "rgb":
        return BinTables(0, rgb, _NO_HSV, *_HSV_DIV)
    tables = BinTables(1, rgb, _hsv_lut(hs_bins, v_bins, min_saturation, min_value), *_HSV_DIV)
    if not _hsv_replica_ok(tables):  # pragma: no cover - an OpenCV rounding otherwise
        tables = tables._replace(mode=2)
    return tables


def _opencv_bins(bgr: np.ndarray, tables: BinTables) -> np.ndarray:
    """``(H, W)`` int32 bins of a whole ``(H, W, 3)`` uint8 BGR image, by numpy and OpenCV."""
    if tables.mode == 0:
        lut = tables.rgb_lut
        return lut[0][bgr[..., 0]] + lut[1][bgr[..., 1]] + lut[2][bgr[..., 2]]
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    return tables.hsv_lut[hsv[..., 0], hsv[..., 1], hsv[..., 2] >> 2]


@dataclass(frozen=True)
class ColourBinner:
    """Maps a BGR image to an image of histogram bin indices, once per frame.

    ``rgb``: ``bins^3`` bins on (B, G, R). ``hsv``: ``hs_bins[0] * hs_bins[1]`` hue-saturation
    bins for the coloured pixels plus ``v_bins`` brightness bins for the dark or grey ones
    (saturation below ``min_saturation`` or value below ``min_value``), after Perez et al.
    2002: hue and saturation stay put when the light gets brighter or dimmer.

    A value: equal and hashed by its parameters. ``tables`` is derived from them when the
    binner is built (an hsv binner also checks then that the kernel's colour conversion
    matches this OpenCV's) and never changes; it takes no part in equality.
    """

    colour_space: str = "hsv"
    rgb_bins: int = 8
    hs_bins: tuple[int, int] = (12, 4)
    v_bins: int = 4
    min_saturation: int = 40
    min_value: int = 40
    tables: BinTables = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        tables = _bin_tables(
            self.colour_space,
            self.rgb_bins,
            tuple(self.hs_bins),
            self.v_bins,
            self.min_saturation,
            self.min_value,
        )
        # A derived field of a frozen dataclass is set this way (dataclasses' own __init__
        # does the same), once, here.
        object.__setattr__(self, "tables", tables)

    @property
    def n_bins(self) -> int:
        if self.colour_space == "rgb":
            return self.rgb_bins**3
        return self.hs_bins[0] * self.hs_bins[1] + max(self.v_bins, 1)

    def __call__(self, bgr: np.ndarray) -> np.ndarray:
        """``(H, W, 3)`` uint8 BGR -> ``(H, W)`` int32 bin indices."""
        if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
            raise ValueError("expected an (H, W, 3) uint8 BGR image")
        return _opencv_bins(bgr, self.tables)

    def frame(self, bgr: np.ndarray, cache: BinCache | None = None) -> FrameBins:
        """The bins of ``bgr`` computed on demand (by the numba kernel, pixel by pixel, the
        first time a rectangle reaches it): a tracker frame only needs the pixels its
        rectangles cover, not the whole image. They go into a buffer of ``cache`` (pass
        the same one frame after frame to reuse it; by default a new buffer)."""
        return FrameBins(self, bgr, cache)


class BinCache:
    """Mutable, unlike everything else here: the ``(H, W)`` int64 buffers that
    :class:`FrameBins` fill, one per image size, reused from frame to frame, and the counter
    of the generations that stamp their entries. Whoever bins frame after frame owns one
    (each :class:`AppearanceModel` does); nothing is shared between two owners.

    Each :meth:`take` hands out a generation no earlier one gave, so a frame knows its own
    entries by their stamp and nothing is cleared per frame (a clear per frame cost page
    faults). ``next`` on the counter is atomic, so threads may share a cache.
    """

    __slots__ = ("_buffers", "_generations")

    def __init__(self) -> None:
        self._buffers: dict[tuple[int, int], np.ndarray] = {}
        self._generations = itertools.count(1)  # 0 marks a buffer that is a bin image

    def take(self, shape: tuple[int, int]) -> tuple[np.ndarray, int]:
        """The buffer for images of ``shape`` and a new generation."""
        generation = next(self._generations)
        buffer = self._buffers.get(shape)
        if buffer is None:  # all entries generation 0: none known to any frame
            buffer = self._buffers[shape] = np.zeros(shape, np.int64)
        return buffer, generation


class BackgroundTest(NamedTuple):
    """What the kernel needs to give a pixel the background bin when it first bins it: the
    pixel is background where ``known`` and within ``threshold`` of ``image`` in each channel
    (:class:`jcmm_viz.cues.ForegroundBinner`); ``bin`` -1: no background."""

    image: np.ndarray  # (H, W, 3) uint8
    known: np.ndarray  # (H, W) bool
    threshold: int
    bin: int


_NO_BACKGROUND = BackgroundTest(
    _read_only(np.zeros((1, 1, 3), np.uint8)), _read_only(np.zeros((1, 1), bool)), 0, -1
)


class FrameBins:
    """The bin image of one BGR frame, filled on demand.

    The numba kernel bins a pixel (with the binner's exact rule, the ``background`` test
    first when there is one) the first time a rectangle reaches it and keeps it for the
    frame's later rectangles: a frame's background is only compared where a rectangle
    reaches, not over the whole image. The kept bins live in ``buffer``,
    the ``(H, W)`` int64 buffer of a :class:`BinCache` (reused from frame to frame), each entry
    stamped ``generation << 32 | bin``: an entry from another frame's generation is simply not
    known, so nothing is cleared per frame, and an older FrameBins still reads only its own
    entries (re-binning a pixel a newer frame took over). :meth:`full` gives the whole bin
    image (the numpy backend uses it). Either way a pixel's bin is the one ``binner(bgr)``
    gives it. ``cache``: the BinCache to take the buffer from; by default a new one (a new
    buffer). ``background``: the :class:`BackgroundTest` of a
    :class:`~jcmm_viz.cues.ForegroundBinner` (its :meth:`~jcmm_viz.cues.ForegroundBinner.frame`
    passes its own), of the frame's size; none by default.
    """

    __slots__ = ("binner", "bgr", "buffer", "generation", "background", "_full")

    def __init__(
        self,
        binner: ColourBinner,
        bgr: np.ndarray,
        cache: BinCache | None = None,
        background: BackgroundTest | None = None,
    ):
        if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
            raise ValueError("expected an (H, W, 3) uint8 BGR image")
        self.binner = binner
        self.bgr = np.ascontiguousarray(bgr)
        self.background = _NO_BACKGROUND if background is None else background
        if self.background.image.shape[:2] not in ((1, 1), bgr.shape[:2]):
            raise ValueError("the background test must be of the frame's size")
        self._full = None
        cache = BinCache() if cache is None else cache
        self.buffer, self.generation = cache.take(bgr.shape[:2])
        if binner.tables.mode == 2:  # pragma: no cover - no exact replica: bin now
            self.buffer[...] = (self.generation << 32) | self.full()

    @property
    def shape(self) -> tuple[int, int]:
        return self.buffer.shape

    def known(self) -> np.ndarray:
        """``(H, W)`` bool: the pixels this frame has binned so far."""
        return (self.buffer >> 32) == self.generation

    def known_bins(self) -> np.ndarray:
        """``(H, W)`` int32 bins of the pixels binned so far, -1 elsewhere."""
        return np.where(self.known(), self.buffer & 0xFFFFFFFF, -1).astype(np.int32)

    def full(self) -> np.ndarray:
        """``(H, W)`` int32 bins of the whole frame, ``binner(bgr)``."""
        if self._full is None:
            self._full = self.binner(self.bgr)
        return self._full


def _lazy_bins_of_every_pixel(bgr: np.ndarray, tables: BinTables) -> np.ndarray:
    """The numba kernel's on-demand bins of every pixel of ``bgr`` (int64) with ``tables``:
    one rectangle covering the whole image, so that each pixel is binned once (tests,
    replica check)."""
    height, width = bgr.shape[:2]
    buffer = np.zeros((height, width), np.int64)
    a = np.array([[-1.0, (height - 1) / 2]])
    b = np.array([[width + 1.0, (height - 1) / 2]])
    top = tables.hsv_lut.max() if tables.mode else tables.rgb_lut.sum(0).max()
    bgr = np.ascontiguousarray(bgr)
    _rect_histograms_numba(
        _kernel_args(buffer, 1, bgr, tables, a, b, height / 2 + 1.0, int(top) + 1)
    )
    return buffer & 0xFFFFFFFF


def _hsv_replica_ok(tables: BinTables) -> bool:
    """Whether the kernel's BGR -> bin with hsv ``tables`` equals cv2.cvtColor's on a sample
    of colours: greys, the saturation and value thresholds, the hue sextants' edges and random
    ones (a few milliseconds, once per binner). The tests check all 2^24 colours."""
    if not HAVE_NUMBA:
        return False
    rng = np.random.default_rng(0)
    levels = [0, 1, 2, 39, 40, 41, 127, 128, 254, 255]
    grid = np.array(np.meshgrid(*[levels] * 3)).reshape(3, -1).T
    sample = np.concatenate([grid, rng.integers(0, 256, (3000, 3))]).astype(np.uint8)
    sample = sample.reshape(40, -1, 3)
    got = _lazy_bins_of_every_pixel(sample, tables)
    return bool(np.array_equal(got, _opencv_bins(sample, tables)))


# ----------------------------------------------------------------------------- geometry


def _frame(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit direction ``(M, 2)``, normal ``(M, 2)`` and length ``(M,)`` of each a -> b."""
    delta = b - a
    length = np.hypot(delta[:, 0], delta[:, 1])
    short = ~(length >= MIN_RECT_LENGTH)
    if short.any():
        safe = np.where(short, 1.0, length)
        d = delta / safe[:, None]
        d[short] = (1.0, 0.0)
        length = np.where(short, MIN_RECT_LENGTH, length)
    else:
        d = delta / length[:, None]
    n = np.empty_like(d)
    np.negative(d[:, 1], out=n[:, 0])
    n[:, 1] = d[:, 0]
    return d, n, length


def rect_axes(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit direction ``(M, 2)``, unit normal ``(M, 2)`` and length ``(M,)`` of each
    rectangle axis ``a -> b`` (``(M, 2)`` float64 px), as the kernel measures them."""
    return _frame(a, b)


def rect_corners(a: np.ndarray, b: np.ndarray, height: float) -> np.ndarray:
    """Corners ``(..., 4, 2)`` of the rectangles ``a -> b`` (``a``, ``b``: ``(..., 2)``).

    Order: ``a + n h``, ``b + n h``, ``b - n h``, ``a - n h`` with ``h = height / 2``.
    """
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    shape = a.shape[:-1]
    a2, b2 = a.reshape(-1, 2), b.reshape(-1, 2)
    d, n, length = _frame(a2, b2)
    b2 = a2 + d * length[:, None]
    nh = n * (0.5 * height)
    corners = np.empty((a2.shape[0], 4, 2))
    np.add(a2, nh, out=corners[:, 0])
    np.add(b2, nh, out=corners[:, 1])
    np.subtract(b2, nh, out=corners[:, 2])
    np.subtract(a2, nh, out=corners[:, 3])
    return corners.reshape(*shape, 4, 2)


# ----------------------------------------------------------------------------- histograms


def _row_spans(a, d, n, length, h, width, height):
    """Rows and column spans (with a 1 px margin) covering each rectangle, clipped."""
    corners = np.stack(
        [a + n * h, a + d * length[:, None] + n * h, a + d * length[:, None] - n * h, a - n * h], 1
    )
    y0 = np.clip(np.floor(corners[..., 1].min(1)) - 1, 0, height - 1).astype(np.int64)
    y1 = np.clip(np.ceil(corners[..., 1].max(1)) + 1, 0, height - 1).astype(np.int64)
    x0 = np.clip(np.floor(corners[..., 0].min(1)) - 1, 0, width - 1).astype(np.int64)
    x1 = np.clip(np.ceil(corners[..., 0].max(1)) + 1, 0, width - 1).astype(np.int64)
    return x0, x1, y0, y1


def _rect_histograms_numpy(bins, n_bins, a, b, h, row_step=1):
    height, width = bins.shape
    m = a.shape[0]
    d, n, length = _frame(a, b)
    x0, x1, y0, y1 = _row_spans(a, d, n, length, h, width, height)
    out = np.zeros((m, n_bins))
    valid = (x1 >= x0) & (y1 >= y0)
    # Candidate pixels: the whole clipped bounding box of each rectangle, expanded raggedly
    # row by row (no Python loop over rectangles).
    rows = np.where(valid, y1 - y0 + 1, 0)
    cols = np.where(valid, x1 - x0 + 1, 0)
    counts = rows * cols
    total = int(counts.sum())
    if total == 0:
        return out
    rect = np.repeat(np.arange(m), counts)
    start = np.cumsum(counts) - counts
    local = np.arange(total) - start[rect]
    py = y0[rect] + local // cols[rect]
    px = x0[rect] + local % cols[rect]
    k = _kernel(
        px.astype(np.float64), py.astype(np.float64), a[rect], d[rect], n[rect], length[rect], h
    )
    keep = k > 0
    if row_step > 1:
        keep &= py % row_step == 0
    np.add.at(out, (rect[keep], bins[py[keep], px[keep]]), k[keep])
    return out


def _kernel(px, py, a, d, n, length, h):
    rx = px - a[:, 0]
    ry = py - a[:, 1]
    s = rx * d[:, 0] + ry * d[:, 1]
    q = rx * n[:, 0] + ry * n[:, 1]
    uq = q / h
    inside = (s >= 0.0) & (s <= length) & (np.abs(q) <= h)
    return np.where(inside, 1.0 - uq * uq, 0.0)


#: Slack (px) of the per-row column spans: the spans only bound the pixels the per-pixel
#: test then decides, so any slack keeps the result; this covers the rounding of the test.
_SPAN_SLACK = 1e-6


#: Everything the numba kernels read and write, as their one argument: numba passes a named
#: tuple as a struct and reads its fields by name. Flat, with the binner's tables spliced in,
#: because a parallel kernel cannot take a tuple nested in its argument. Built only by
#: :func:`_kernel_args`.
_KernelArgs = NamedTuple(
    "_KernelArgs",
    [
        ("buffer", np.ndarray),  # (H, W) int64: the bin image (generation 0) or stamped entries
        ("generation", int),
        ("bgr", np.ndarray),  # (H, W, 3) uint8, read where a pixel is binned on demand
        *BinTables.__annotations__.items(),  # mode, rgb_lut, hsv_lut, sdiv, hdiv
        ("a", np.ndarray),  # (M, 2) start of each rectangle
        ("d", np.ndarray),  # (M, 2) its unit direction
        ("n", np.ndarray),  # (M, 2) its unit normal
        ("length", np.ndarray),  # (M,)
        ("h", float),  # half the rectangles' height
        ("out", np.ndarray),  # (M, n_bins) float64 zeros: the histograms
        ("row_step", int),  # only the image rows y with y % row_step == 0 are visited
        # the BackgroundTest: a pixel binned on demand is first tested against it
        ("background", np.ndarray),  # (H, W, 3) uint8
        ("known", np.ndarray),  # (H, W) bool
        ("threshold", int),
        ("background_bin", int),  # -1: no background
    ],
)


def _kernel_args(
    buffer, generation, bgr, tables, a, b, h, n_bins, row_step=1, background=None
) -> _KernelArgs:
    """The kernels' argument for the rectangles ``a -> b`` (``(M, 2)`` float64, C order)."""
    d, n, length = _frame(a, b)
    out = np.zeros((a.shape[0], n_bins))
    test = _NO_BACKGROUND if background is None else background
    return _KernelArgs(
        buffer, generation, bgr, *tables, a, d, n, length, h, out, row_step, *test
    )  # fmt: skip


if HAVE_NUMBA:

    @numba.njit(cache=True, nogil=True, inline="always")
    def _clip_index(value, top):  # pragma: no cover
        return np.int64(min(max(value, 0.0), top))

    @numba.njit(cache=True, nogil=True)
    def _one_rectangle(i, args, weights):  # pragma: no cover
        """Rectangle ``i`` into ``args.out[i]``: the rows of its bounding box (that of
        :func:`_row_spans`); per row, only the columns between the bounds where ``0 <= s <= L``
        and ``|q| <= h`` can hold (widened by a pixel), each still decided by the per-pixel
        test: the same pixels, visited in the same order (row by row, left to right), as a
        scan of the whole box, so the same sums. ``weights``: scratch, the image's width.

        ``generation`` 0: ``buffer`` is the bin image. Else ``buffer`` holds ``generation << 32
        | bin`` for the pixels binned this frame; any other entry is binned from ``bgr`` on
        first touch and stamped (two threads binning one pixel write the same entry)."""
        buffer, generation, bgr, h, out = args.buffer, args.generation, args.bgr, args.h, args.out
        height, width = buffer.shape
        tol = _SPAN_SLACK
        stamp = generation << 32
        ax, ay = args.a[i, 0], args.a[i, 1]
        dx, dy = args.d[i, 0], args.d[i, 1]
        nx, ny = args.n[i, 0], args.n[i, 1]
        L = args.length[i]
        # The bounding box of the corners with a 1 px margin, as _row_spans computes it.
        bx, by = ax + dx * L, ay + dy * L
        cx = (ax + nx * h, bx + nx * h, bx - nx * h, ax - nx * h)
        cy = (ay + ny * h, by + ny * h, by - ny * h, ay - ny * h)
        y0 = _clip_index(math.floor(min(cy)) - 1, height - 1)
        y1 = _clip_index(math.ceil(max(cy)) + 1, height - 1)
        x0 = _clip_index(math.floor(min(cx)) - 1, width - 1)
        x1 = _clip_index(math.ceil(max(cx)) + 1, width - 1)
        left = x0 - 1.0
        right = x1 + 1.0
        # The bounds only need to hold the members (the test decides): reciprocals do.
        inv_dx = 1.0 / dx if dx != 0.0 else 0.0
        inv_nx = 1.0 / nx if nx != 0.0 else 0.0
        step = args.row_step
        for py in range(y0 + (step - y0 % step) % step, y1 + 1, step):
            ry = py - ay
            lo, hi = left, right
            sy = ry * dy  # s = rx dx + sy in [0, L]
            if dx != 0.0:
                t1 = ax + (-tol - sy) * inv_dx
                t2 = ax + (L + tol - sy) * inv_dx
                lo = max(lo, min(t1, t2))
                hi = min(hi, max(t1, t2))
            elif sy < -tol or sy > L + tol:
                continue
            qy = ry * ny  # q = rx nx + qy in [-h, h]
            if nx != 0.0:
                t1 = ax + (-h - tol - qy) * inv_nx
                t2 = ax + (h + tol - qy) * inv_nx
                lo = max(lo, min(t1, t2))
                hi = min(hi, max(t1, t2))
            elif qy < -h - tol or qy > h + tol:
                continue
            if not lo <= hi:
                continue
            c0 = max(x0, int(math.floor(lo)) - 1)
            c1 = min(x1, int(math.ceil(hi)) + 1)
            # First the row's weights, -1 off the rectangle (a branch-free loop), then
            # the additions in pixel order.
            count = c1 - c0 + 1
            for j in range(count):
                rx = (c0 + j) - ax
                s = rx * dx + ry * dy
                q = rx * nx + ry * ny
                uq = q / h
                inside = not (s < 0.0 or s > L or abs(q) > h)  # the old test, NaN alike
                weights[j] = (1.0 - uq * uq) if inside else -1.0
            for j in range(count):
                w = weights[j]
                if w < 0.0:
                    continue
                px = c0 + j
                entry = buffer[py, px]
                if generation == 0:
                    k = entry
                elif (entry >> 32) == generation:
                    k = entry & 0xFFFFFFFF
                else:
                    # The bin ForegroundBinner.__call__ gives the pixel, written out here (a
                    # call per pixel costs more than the binning).
                    cb = np.int64(bgr[py, px, 0])
                    cg = np.int64(bgr[py, px, 1])
                    cr = np.int64(bgr[py, px, 2])
                    near = args.background_bin >= 0 and args.known[py, px]
                    if near:
                        near = (
                            abs(cb - np.int64(args.background[py, px, 0])) <= args.threshold
                            and abs(cg - np.int64(args.background[py, px, 1])) <= args.threshold
                            and abs(cr - np.int64(args.background[py, px, 2])) <= args.threshold
                        )
                    if near:
                        k = np.int64(args.background_bin)
                    elif args.mode == 0:
                        lut = args.rgb_lut
                        k = np.int64(lut[0, cb] + lut[1, cg] + lut[2, cr])
                    else:  # OpenCV's RGB2HSV_b (hue 0..179), integer for integer
                        v = max(cb, cg, cr)
                        diff = v - min(cb, cg, cr)
                        sat = (diff * args.sdiv[v] + 2048) >> 12
                        if v == cr:
                            hue = cg - cb
                        elif v == cg:
                            hue = cb - cr + 2 * diff
                        else:
                            hue = cr - cg + 4 * diff
                        hue = (hue * args.hdiv[diff] + 2048) >> 12
                        if hue < 0:
                            hue += 180
                        k = np.int64(args.hsv_lut[hue, sat, v >> 2])
                    buffer[py, px] = stamp | k
                out[i, k] += w

    @numba.njit(cache=True, nogil=True)
    def _rect_histograms_numba(args):  # pragma: no cover
        """Every rectangle in turn (see :func:`_one_rectangle`)."""
        weights = np.empty(args.buffer.shape[1] + 3)
        for i in range(args.a.shape[0]):
            _one_rectangle(i, args, weights)
        return args.out

    @numba.njit(cache=True, nogil=True, parallel=True)
    def _rect_histograms_parallel(args):  # pragma: no cover
        """The rectangles shared among threads, each rectangle's sums by one thread in the
        same order as :func:`_rect_histograms_numba`: the same histograms, bit for bit."""
        for i in numba.prange(args.a.shape[0]):
            weights = np.empty(args.buffer.shape[1] + 3)
            _one_rectangle(i, args, weights)
        return args.out


#: Fewer rectangles than this are scored in the calling thread. A JCMMPF joint (N <= 1000)
#: is then scored serially, leaving the second core to the thread that decodes the next
#: frame (``track``'s read-ahead) and to the recording's encoder: end to end at N=200 that
#: measured faster than sharing its 200 rectangles (benchmarks/track_speed.py,
#: docs/benchmarks.md). SPF's thousands of combinations are still shared.
PARALLEL_MIN_RECTANGLES = 1024
_PARALLEL_LOCK = threading.Lock()
_NO_BGR = np.zeros((1, 1, 3), np.uint8)
#: The tables of a bin image given whole (generation 0: the kernel bins nothing).
_PLAIN_TABLES = BinTables(0, _read_only(np.zeros((3, 1), np.int32)), _NO_HSV, *_HSV_DIV)


def rect_histograms(
    bins: np.ndarray,
    n_bins: int,
    a: np.ndarray,
    b: np.ndarray,
    height: float,
    *,
    backend: str = "auto",
    row_step: int = 1,
) -> np.ndarray:
    """Unnormalised kernel-weighted histograms ``(M, n_bins)`` of the rectangles ``a -> b``.

    ``bins``: ``(H, W)`` int bin image from :class:`ColourBinner`, or a :class:`FrameBins`
    (binned on demand); ``a``, ``b``: ``(M, 2)`` pixels (non-finite rows give empty
    histograms); ``height``: ArmHeight in pixels.
    ``backend``: ``numba``, ``numpy`` or ``auto`` (numba when installed).
    ``row_step``: visit only the image rows ``y % row_step == 0`` (a sample of a wide
    rectangle's pixels), each counted ``row_step`` times; 1 visits every pixel.
    """
    row_step = operator.index(row_step)
    if row_step < 1:
        raise ValueError(f"row_step must be >= 1, got {row_step}")
    a = np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.ascontiguousarray(b, dtype=np.float64).reshape(-1, 2)
    if a.shape != b.shape:
        a, b = (np.ascontiguousarray(x) for x in np.broadcast_arrays(a, b))
    if height <= 0:
        raise ValueError("height must be > 0")
    finite = np.isfinite(a).all(1) & np.isfinite(b).all(1)
    if not finite.all():
        a = np.where(finite[:, None], a, -1e6)
        b = np.where(finite[:, None], b, -1e6)
    h = 0.5 * float(height)
    if backend == "auto":
        backend = "numba" if HAVE_NUMBA else "numpy"
    if backend == "numpy":
        full = bins.full() if isinstance(bins, FrameBins) else bins
        return _stepped(_rect_histograms_numpy(full, n_bins, a, b, h, row_step), row_step)
    if backend != "numba" or not HAVE_NUMBA:
        raise ValueError(f"backend {backend!r} is not available")
    background = None
    if isinstance(bins, FrameBins):
        source = (bins.buffer, bins.generation, bins.bgr, bins.binner.tables)
        background = bins.background
    else:  # a whole bin image: generation 0, nothing to bin
        source = (np.ascontiguousarray(bins, dtype=np.int64), 0, _NO_BGR, _PLAIN_TABLES)
    args = _kernel_args(*source, a, b, h, n_bins, row_step, background)
    # Many rectangles: shared among numba's threads (the same sums, bit for bit). One caller
    # at a time (numba's workqueue threading layer is not re-entrant); another caller
    # meanwhile runs the serial kernel.
    if a.shape[0] >= PARALLEL_MIN_RECTANGLES:
        configure_threads()  # before numba.get_num_threads() starts the threads
        if numba.get_num_threads() > 1 and _PARALLEL_LOCK.acquire(blocking=False):
            try:
                return _stepped(_rect_histograms_parallel(args), row_step)
            finally:
                _PARALLEL_LOCK.release()
    return _stepped(_rect_histograms_numba(args), row_step)


def _stepped(hist: np.ndarray, row_step: int) -> np.ndarray:
    """Histograms of every ``row_step``-th row, scaled back to the rectangle's size."""
    return hist if row_step == 1 else hist * float(row_step)


def bhattacharyya(hist: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Bhattacharyya coefficients ``(M,)`` of unnormalised ``(M, B)`` histograms against the
    normalised reference ``(B,)``; an empty histogram scores 0."""
    total = hist.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        bc = np.sqrt(hist) @ np.sqrt(ref) / np.sqrt(total)
    return np.where(total > 0, bc, 0.0)


def _normalised(hist: np.ndarray) -> np.ndarray:
    total = hist.sum()
    if total <= 0:
        raise ValueError("empty reference histogram")
    return hist / total


# ----------------------------------------------------------------------------- the model


@dataclass(frozen=True, eq=False)
class AppearanceModel:
    """Reference histograms from frame 0 and the log-likelihood of rectangles against them.

    ``log L = -lambda (1 - BC(limb, ref))`` and, with the end cap, ``- cap_weight *
    BC(cap, ref)``: a ``cap_length`` px rectangle beyond the joint must not look like the limb
    (a rectangle stopping short of the joint matches a normalised histogram as well as the
    whole one; the cap sees the difference). The cap starts ``cap_gaps[j]`` px past the joint:
    a limb's silhouette runs on past its joint by about its half-width, measured at frame 0.

    Frozen; the one mutable thing it holds is ``bin_cache``, its own :class:`BinCache` for
    :meth:`frame_bins`.
    """

    binner: ColourBinner
    refs: dict[int, np.ndarray]  # joint -> normalised (B,) histogram of the bone ending at it
    arm_height: float
    likelihood_lambda: float
    end_cap: bool
    end_cap_length: float
    end_cap_weight: float
    backend: str = "auto"
    cap_gaps: dict[int, float] | None = None
    log_odds: dict[int, np.ndarray] | None = None  # joint -> (B,) limb vs image, when used
    score: str = "bhattacharyya"
    end_offsets: dict[int, float] | None = None  # joint -> px the limb colour runs past it
    #: The pyramid level the model's pixels are at (jcmm_viz.cues): frames are averaged down
    #: by this before they are binned; 1 is full resolution.
    scale: float = 1.0
    #: Root -> per-bin log-odds of the rectangle just above it at frame 0 (what surrounds a
    #: shoulder: background, the head's side), against the whole image; None without.
    context_odds: dict[int, np.ndarray] | None = None
    #: Per-frame rectangles visit every ``row_step``-th image row (a wide rectangle's sample;
    #: the frame-0 references are learnt from every pixel).
    row_step: int = 1
    #: Mutable: the buffers :meth:`frame_bins` fills, this model's alone (a new one for each
    #: model, ``dataclasses.replace`` included); no part of the model's value.
    bin_cache: BinCache = field(default_factory=BinCache, init=False, repr=False)

    @classmethod
    def from_frame(
        cls,
        bgr: np.ndarray,
        pixels: np.ndarray,
        parents: tuple[int, ...],
        *,
        binner: ColourBinner,
        arm_height: float,
        likelihood_lambda: float,
        end_cap: bool,
        end_cap_length: float,
        end_cap_weight: float,
        backend: str = "auto",
        score: str = "bhattacharyya",
    ) -> AppearanceModel:
        """Build the references from the frame-0 image and its projected ground truth
        ``pixels`` ``(K, 2)``: a bone rectangle per child joint, a patch per root.

        ``score="log_odds"`` also builds, per bone, the log-odds of each colour bin between
        the bone's middle (20-80% of its length, clear of the neighbouring limbs) and the
        whole frame-0 image; see :meth:`log_likelihood`."""
        if score not in ("bhattacharyya", "log_odds"):
            raise ValueError("score must be bhattacharyya or log_odds")
        bins = binner(bgr)
        nb = binner.n_bins
        refs = _references(bins, nb, pixels, parents, arm_height, backend)
        gaps = {
            j: _half_width(bins, nb, pixels[p], pixels[j], refs[j], backend)
            for j, p in enumerate(parents)
            if p >= 0
        }
        odds = offsets = None
        if score == "log_odds":
            odds = _log_odds_tables(bins, nb, pixels, parents, refs, arm_height, backend)
            offsets = _end_offsets(bins, nb, pixels, parents, odds, arm_height, backend)
        return cls(
            binner,
            refs,
            arm_height,
            likelihood_lambda,
            end_cap,
            end_cap_length,
            end_cap_weight,
            backend,
            gaps,
            odds,
            score,
            offsets,
        )

    def with_context(self, bgr: np.ndarray, contexts: dict[int, tuple[np.ndarray, np.ndarray]]):
        """This model with the context odds of each root of ``contexts`` (root -> the
        frame-0 rectangle ``(a, b)`` px above it, at this model's level) learnt from the
        frame-0 image ``bgr`` (at this model's level)."""
        bins = self.binner(bgr)
        nb = self.binner.n_bins
        background = _smoothed(np.bincount(bins.ravel(), minlength=nb).astype(np.float64))
        odds = {}
        for j, (a, b) in contexts.items():
            hist = rect_histograms(
                bins, nb, a[None], b[None], self.arm_height, backend=self.backend
            )
            if hist.sum() > 0:
                odds[j] = _log_odds(hist[0], background)
        return dataclasses.replace(self, context_odds=odds or None)

    def context_log_likelihood(self, bins, joint: int, a: np.ndarray, b: np.ndarray):
        """``(M,)`` log-odds evidence of the rectangles ``a -> b`` above root ``joint``
        against its frame-0 context (0 where there is no context or nothing to score)."""
        if not self.context_odds or joint not in self.context_odds:
            return np.zeros(len(np.atleast_2d(a)))
        hist = rect_histograms(
            bins,
            self.binner.n_bins,
            a,
            b,
            self.arm_height,
            backend=self.backend,
            row_step=self.row_step,
        )
        ll = self.likelihood_lambda * (hist @ self.context_odds[joint]) / self.arm_height
        return np.where(np.isfinite(ll), ll, 0.0)

    def frame_bins(self, bgr: np.ndarray) -> FrameBins | np.ndarray:
        """A full-size frame's bins for :meth:`log_likelihood`, at this model's level:
        :meth:`level_bins` of the frame averaged down by ``scale``."""
        return self.level_bins(downscale(bgr, self.scale))

    def level_bins(self, bgr: np.ndarray) -> FrameBins | np.ndarray:
        """The bins of a frame already at this model's level (a caller that needs the level
        image for another cue too averages it down once): binned on demand with numba, the
        whole bin image with the numpy backend."""
        backend = self.backend
        if backend == "auto":
            backend = "numba" if HAVE_NUMBA else "numpy"
        return self.binner.frame(bgr, self.bin_cache) if backend == "numba" else self.binner(bgr)

    def log_likelihood(
        self,
        bins: np.ndarray,
        joint: int,
        parent_px: np.ndarray,
        joint_px: np.ndarray,
        visible: np.ndarray,
        root: bool = False,
    ) -> np.ndarray:
        """``(M,)`` log-likelihoods of the rectangles ``parent_px -> joint_px`` (``(M, 2)``
        or ``(2,)`` each); ``-inf`` where not ``visible``. For a root, ``parent_px`` is
        ignored and a square patch around ``joint_px`` is scored."""
        return self._scored(bins, joint, parent_px, joint_px, visible, root, None)

    def log_likelihood_parts(
        self,
        bins: np.ndarray,
        joint: int,
        parent_px: np.ndarray,
        joint_px: np.ndarray,
        visible: np.ndarray,
        root: bool = False,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """:meth:`log_likelihood` (the same bits) and its parts, name -> ``(M,)``: where a
        rectangle is scored they sum to its log-likelihood (up to rounding), elsewhere they
        are 0. ``colour``: the colour bins' evidence (with the Bhattacharyya score, the whole
        score); ``foreground``: the background bin's (a :class:`~jcmm_viz.cues.ForegroundBinner`
        only; its log-odds is the evidence that the rectangle covers background); ``end_cap``:
        the end cap's (when on)."""
        parts: dict[str, np.ndarray] = {}
        ll = self._scored(bins, joint, parent_px, joint_px, visible, root, parts)
        scored = np.isfinite(ll)
        return ll, {name: np.where(scored, part, 0.0) for name, part in parts.items()}

    def _scored(self, bins, joint, parent_px, joint_px, visible, root, parts) -> np.ndarray:
        """The log-likelihoods; their parts into ``parts`` (unmasked) unless it is None. The
        total is computed as it always was, never from the parts."""
        joint_px = np.atleast_2d(joint_px)
        parent_px = np.asarray(parent_px, np.float64)
        if parent_px.shape != joint_px.shape:  # one parent pixel for every rectangle
            parent_px = np.broadcast_to(parent_px, joint_px.shape).copy()
        ref = self.refs[joint]
        nb = self.binner.n_bins
        if root:
            a, b = _patch(joint_px, self.arm_height)
            height = 2.0 * self.arm_height
        else:
            a, b = parent_px, joint_px
            height = self.arm_height
        if self.score == "log_odds":
            # Summed (not averaged) evidence in px of limb: a rectangle stopping short of the
            # joint misses limb pixels, one running past it collects non-limb ones.
            end = b
            if not root and self.end_offsets:
                d, _, _ = _frame(
                    np.ascontiguousarray(a, np.float64), np.ascontiguousarray(b, np.float64)
                )
                end = b + d * self.end_offsets[joint]
            hist = rect_histograms(
                bins, nb, a, end, height, backend=self.backend, row_step=self.row_step
            )
            ll = self.likelihood_lambda * (hist @ self.log_odds[joint]) / height
            if parts is not None:
                odds = self.log_odds[joint]
                if isinstance(self.binner, ForegroundBinner):
                    # The background bin's share; the colours' is the rest (no copy of the
                    # histograms per call: this runs for every scored set of particles).
                    bg = self.binner.background_bin
                    foreground = self.likelihood_lambda * (hist[:, bg] * odds[bg]) / height
                    parts["colour"] = ll - foreground
                    parts["foreground"] = foreground
                else:
                    parts["colour"] = ll
        else:
            hist = rect_histograms(
                bins, nb, a, b, height, backend=self.backend, row_step=self.row_step
            )
            ll = -self.likelihood_lambda * (1.0 - bhattacharyya(hist, ref))
            if parts is not None:
                parts["colour"] = ll
        if self.end_cap and not root:
            d, _, _ = _frame(
                np.ascontiguousarray(a, np.float64), np.ascontiguousarray(b, np.float64)
            )
            gap = self.cap_gaps.get(joint, 0.0) if self.cap_gaps else 0.0
            cap_start = joint_px + d * gap
            cap_end = joint_px + d * (gap + self.end_cap_length)
            cap = rect_histograms(
                bins, nb, cap_start, cap_end, height, backend=self.backend, row_step=self.row_step
            )
            cap_ll = self.end_cap_weight * bhattacharyya(cap, ref)
            ll = ll - cap_ll
            if parts is not None:
                parts["end_cap"] = -cap_ll
        empty = ~np.isfinite(ll)
        return np.where(visible & ~empty, ll, -np.inf)


class EmptyReferenceError(ValueError):
    """A joint's frame-0 rectangle covers no pixel of the image (``joint``: its index)."""

    def __init__(self, joint: int) -> None:
        super().__init__(f"joint {joint}: its frame-0 rectangle lies outside the image")
        self.joint = joint


def _references(bins, n_bins, pixels, parents, arm_height, backend) -> dict[int, np.ndarray]:
    """Joint -> the normalised frame-0 histogram of the bone ending at it (a patch for a root)."""
    refs = {}
    for j, p in enumerate(parents):
        a, b = (pixels[p], pixels[j]) if p >= 0 else _patch(pixels[j], arm_height)
        hist = rect_histograms(
            bins, n_bins, a[None], b[None], _height(p, arm_height), backend=backend
        )[0]
        if hist.sum() <= 0:
            raise EmptyReferenceError(j)
        refs[j] = _normalised(hist)
    return refs


def _log_odds_tables(bins, n_bins, pixels, parents, refs, arm_height, backend):
    """Joint -> per-bin log-odds of the bone's middle (20-80% of its length, clear of the
    neighbouring limbs; the patch for a root) against the whole frame-0 image."""
    image_hist = np.bincount(bins.ravel(), minlength=n_bins).astype(np.float64)
    background = _smoothed(image_hist)
    odds = {}
    for j, p in enumerate(parents):
        if p < 0:
            odds[j] = _log_odds(refs[j], background)
            continue
        a, b = pixels[p], pixels[j]
        inner = rect_histograms(
            bins, n_bins, (a + 0.2 * (b - a))[None], (a + 0.8 * (b - a))[None], arm_height,
            backend=backend,
        )[0]  # fmt: skip
        odds[j] = _log_odds(inner if inner.sum() > 0 else refs[j], background)
    return odds


def _end_offsets(bins, n_bins, pixels, parents, odds, arm_height, backend) -> dict[int, float]:
    """Joint -> where the limb's colour ends along its axis, relative to the joint, at frame 0
    (px): a rounded sleeve runs on past the elbow, an oblique glove starts before the wrist."""
    offsets = {}
    steps = np.arange(-END_OFFSET_RANGE, END_OFFSET_RANGE + 0.5, 1.0)
    for j, p in enumerate(parents):
        if p < 0:
            continue
        d, _, _ = _frame(pixels[p][None], pixels[j][None])
        ends = pixels[j] + steps[:, None] * d
        hist = rect_histograms(bins, n_bins, pixels[p][None], ends, arm_height, backend=backend)
        offsets[j] = float(steps[np.argmax(hist @ odds[j])])
    return offsets


def _half_width(bins, n_bins, a, b, ref, backend, max_px: int = 40, strip: float = 2.0) -> float:
    """Half-width in px of the limb ``a -> b`` in the frame-0 image: how far from the axis
    thin strips parallel to it still look like the limb (BC >= 0.5), the mean of both sides."""
    d, n, _ = _frame(a[None], b[None])
    offsets = np.arange(1, max_px + 1, dtype=np.float64)
    sides = []
    for sign in (1.0, -1.0):
        shift = sign * offsets[:, None] * n
        hist = rect_histograms(bins, n_bins, a + shift, b + shift, strip, backend=backend)
        like = bhattacharyya(hist, ref) >= 0.5
        sides.append(float(np.argmin(like)) if not like.all() else float(max_px))
    return 0.5 * (sides[0] + sides[1])


#: The search range (px) for where a limb's colour ends around its joint at frame 0.
END_OFFSET_RANGE = 20.0

#: Bound on a colour bin's log-odds, so one rare colour cannot dominate a rectangle.
LOG_ODDS_CLIP = 3.0


#: Share of the image's colours mixed into a limb's colour model: a colour never seen on the
#: limb gets log-odds log(LIMB_MIX), not the -inf (or, with additive smoothing of a small
#: sample, the spurious positive value) it would otherwise have.
LIMB_MIX = 0.05


def _smoothed(hist: np.ndarray, alpha: float = 1.0) -> np.ndarray:
    """Additively smoothed, normalised histogram (no empty bins)."""
    return (hist + alpha) / (hist.sum() + alpha * hist.size)


def _log_odds(limb_hist: np.ndarray, background: np.ndarray) -> np.ndarray:
    """Per-bin ``log(p_limb / p_image)``, clipped to +-LOG_ODDS_CLIP."""
    limb = (1.0 - LIMB_MIX) * _normalised(limb_hist) + LIMB_MIX * background
    return np.clip(np.log(limb / background), -LOG_ODDS_CLIP, LOG_ODDS_CLIP)


def _height(parent: int, arm_height: float) -> float:
    return arm_height if parent >= 0 else 2.0 * arm_height


def _patch(centre: np.ndarray, arm_height: float) -> tuple[np.ndarray, np.ndarray]:
    """A square ``2 * arm_height`` wide around ``centre``, as a horizontal rectangle."""
    offset = np.array([arm_height, 0.0])
    return centre - offset, centre + offset
