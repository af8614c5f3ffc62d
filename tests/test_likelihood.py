"""Unit tests of jcmm_viz.likelihood: rectangle histograms, colour bins, the appearance model."""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from jcmm_viz.cli.main import cli
from jcmm_viz.likelihood import (
    HAVE_NUMBA,
    MIN_RECT_LENGTH,
    AppearanceModel,
    BinCache,
    ColourBinner,
    bhattacharyya,
    rect_corners,
    rect_histograms,
)
from jcmm_viz.threads import configure_threads

BACKENDS = [
    "numpy",
    pytest.param("numba", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="no numba")),
]


@functools.cache
def _shared(binner: ColourBinner) -> ColourBinner:
    return binner


def get_binner(colour_space: str = "hsv", **kwargs) -> ColourBinner:
    """One instance per distinct configuration: an hsv binner builds a 180x256x64 table and
    checks the kernel's colour conversion when it is built, about 0.1 s."""
    return _shared(ColourBinner(colour_space, **kwargs))


# ----------------------------------------------------------------------------- reference


def naive_histograms(bins: np.ndarray, n_bins: int, a, b, height: float) -> np.ndarray:
    """The module docstring's definition, one pixel at a time over the whole image.

    Pixel (x, y) has its centre at (x, y). With d = unit(b - a), n = (-d_y, d_x):
    s = (p - a).d, q = (p - a).n; inside <=> 0 <= s <= L and |q| <= h, h = height / 2;
    weight 1 - (q / h)^2 (Epanechnikov across the limb, uniform along it). Rectangles shorter
    than MIN_RECT_LENGTH run MIN_RECT_LENGTH px along +u from a. Non-finite ends: empty.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    rows, cols = bins.shape
    h = 0.5 * height
    out = np.zeros((a.shape[0], n_bins))
    for i in range(a.shape[0]):
        (ax, ay), (bx, by) = a[i], b[i]
        if not np.isfinite([ax, ay, bx, by]).all():
            continue
        length = float(np.hypot(bx - ax, by - ay))
        if length >= MIN_RECT_LENGTH:
            dx, dy = (bx - ax) / length, (by - ay) / length
        else:
            dx, dy, length = 1.0, 0.0, MIN_RECT_LENGTH
        nx, ny = -dy, dx
        for y in range(rows):
            for x in range(cols):
                s = (x - ax) * dx + (y - ay) * dy
                q = (x - ax) * nx + (y - ay) * ny
                if 0.0 <= s <= length and abs(q) <= h:
                    out[i, bins[y, x]] += 1.0 - (q / h) ** 2
    return out


def random_rectangles(
    rng: np.random.Generator, m: int, width: int, height: int, max_length: float | None = None
) -> tuple:
    """``(a, b)`` ``(m, 2)``: a mix of rotated, partly off-image, tiny and off-image ones."""
    max_length = max_length or 0.6 * max(width, height)
    kind = rng.integers(0, 5, m)
    a = np.stack([rng.uniform(0, width, m), rng.uniform(0, height, m)], axis=1)
    length = rng.uniform(1.0, max_length, m)
    tiny = np.flatnonzero(kind == 2)
    length[tiny] = rng.uniform(0.0, 0.999, tiny.size)
    length[tiny[::3]] = 0.0  # exactly a == b
    # Partly off-image: start on an edge, up to 10 px outside it; every direction.
    edge = np.flatnonzero(kind == 3)
    side = rng.integers(0, 4, edge.size)
    a[edge[side == 0], 0] = -rng.uniform(0, 10, (side == 0).sum())
    a[edge[side == 1], 0] = width - 1 + rng.uniform(0, 10, (side == 1).sum())
    a[edge[side == 2], 1] = -rng.uniform(0, 10, (side == 2).sum())
    a[edge[side == 3], 1] = height - 1 + rng.uniform(0, 10, (side == 3).sum())
    angle = rng.uniform(0.0, 2.0 * np.pi, m)
    b = a + length[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    # Fully off-image: far left, right, above or below.
    gone = np.flatnonzero(kind == 4)
    shift = np.array([[-2.0, 0.0], [2.0, 0.0], [0.0, -2.0], [0.0, 2.0]]) * (max_length + 20.0)
    pick = shift[rng.integers(0, 4, gone.size)]
    a[gone] += pick
    b[gone] += pick
    return a, b


@pytest.fixture(scope="module")
def small_bins() -> np.ndarray:
    return np.random.default_rng(11).integers(0, 7, (30, 40)).astype(np.int32)


# ----------------------------------------------------------------------------- histograms


@pytest.mark.parametrize("backend", BACKENDS)
def test_rect_histograms_match_naive_loop(small_bins: np.ndarray, backend: str) -> None:
    rng = np.random.default_rng(12)
    a, b = random_rectangles(rng, 60, 40, 30)
    # Hand-picked cases: tiny, zero-length, exactly at an edge, crossing a corner, huge.
    extra_a = np.array([[10.0, 10.0], [20.3, 7.7], [0.0, 0.0], [-5.0, -5.0], [-100.0, 15.0]])
    extra_b = np.array([[10.4, 10.3], [20.3, 7.7], [39.0, 0.0], [6.0, 4.0], [200.0, 15.0]])
    a, b = np.concatenate([a, extra_a]), np.concatenate([b, extra_b])
    for height in (1.0, 3.5, 10.0):
        got = rect_histograms(small_bins, 7, a, b, height, backend=backend)
        want = naive_histograms(small_bins, 7, a, b, height)
        assert got.shape == (len(a), 7)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    # The random mix exercised every case: some empty, some partial, some in full.
    totals = want.sum(axis=1)
    assert (totals == 0).sum() >= 5 and (totals > 0).sum() >= 30


def test_rect_histogram_exact_hand_computed_value() -> None:
    # Axis-aligned, a = (5, 5) -> b = (15, 5), height 4 (h = 2): columns 5..15 (both ends
    # inclusive), rows 4, 5, 6 with weights 0.75, 1, 0.75; rows 3 and 7 have |q| = h: weight 0.
    bins = np.tile(np.arange(20, dtype=np.int32) % 4, (12, 1))  # bin = column mod 4
    hist = rect_histograms(bins, 4, [[5.0, 5.0]], [[15.0, 5.0]], 4.0)[0]
    per_column = 0.75 + 1.0 + 0.75
    columns = np.bincount(np.arange(5, 16) % 4, minlength=4)  # [2, 3, 3, 3]
    np.testing.assert_allclose(hist, per_column * columns, rtol=1e-14)
    assert hist.sum() == pytest.approx(27.5)


def test_rect_histogram_tiny_rectangle_runs_one_pixel_along_u() -> None:
    bins = np.arange(100, dtype=np.int32).reshape(10, 10)  # one bin per pixel
    for b in ([5.0, 5.0], [5.3, 4.6], [4.5, 5.5]):
        hist = rect_histograms(bins, 100, [[5.0, 5.0]], [b], 2.0)[0]
        # From (5, 5) to (6, 5): pixels (5, 5) and (6, 5), on the axis (weight 1).
        np.testing.assert_array_equal(np.flatnonzero(hist), [55, 56])
        np.testing.assert_allclose(hist[[55, 56]], 1.0)


def test_rect_histograms_nonfinite_rows_are_empty_and_height_checked(small_bins) -> None:
    a = np.array([[5.0, 5.0], [np.nan, 3.0], [5.0, 5.0]])
    b = np.array([[20.0, 9.0], [10.0, 10.0], [np.inf, 9.0]])
    hist = rect_histograms(small_bins, 7, a, b, 4.0)
    assert hist[0].sum() > 0
    np.testing.assert_array_equal(hist[1:], 0.0)
    with pytest.raises(ValueError, match="height"):
        rect_histograms(small_bins, 7, a, b, 0.0)
    with pytest.raises(ValueError, match="backend"):
        rect_histograms(small_bins, 7, a, b, 4.0, backend="cuda")


def test_rect_histograms_broadcast_one_parent_to_many_joints(small_bins) -> None:
    joints = np.array([[20.0, 20.0], [30.0, 5.0], [2.0, 25.0]])
    one = rect_histograms(small_bins, 7, [10.0, 10.0], joints, 5.0)
    many = rect_histograms(small_bins, 7, np.tile([10.0, 10.0], (3, 1)), joints, 5.0)
    np.testing.assert_array_equal(one, many)


@pytest.mark.skipif(not HAVE_NUMBA, reason="no numba")
def test_numba_and_numpy_backends_agree_on_a_full_frame() -> None:
    rng = np.random.default_rng(13)
    bins = rng.integers(0, 52, (480, 640)).astype(np.int32)
    a, b = random_rectangles(rng, 400, 640, 480, max_length=150.0)
    for height in (2.0, 10.0, 23.0):
        fast = rect_histograms(bins, 52, a, b, height, backend="numba")
        slow = rect_histograms(bins, 52, a, b, height, backend="numpy")
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=0)
        assert (fast.sum(1) > 0).sum() > 200
    # bins of another integer dtype give the same result.
    np.testing.assert_allclose(
        rect_histograms(bins.astype(np.int64), 52, a, b, 10.0, backend="numba"),
        rect_histograms(bins, 52, a, b, 10.0, backend="numba"),
        rtol=1e-12,
    )


def test_weighted_pixels_lie_inside_rect_corners() -> None:
    rng = np.random.default_rng(14)
    bins = np.arange(30 * 40, dtype=np.int32).reshape(30, 40)  # one bin per pixel
    a, b = random_rectangles(rng, 40, 40, 30)
    hist = rect_histograms(bins, bins.size, a, b, 6.0)
    corners = rect_corners(a, b, 6.0)
    for i in range(len(a)):
        poly = corners[i].astype(np.float32)
        for flat in np.flatnonzero(hist[i]):
            y, x = divmod(int(flat), 40)
            assert cv2.pointPolygonTest(poly, (float(x), float(y)), True) >= -1e-4


# ----------------------------------------------------------------------------- geometry


def test_rect_corners_exact_and_geometry() -> None:
    np.testing.assert_allclose(
        rect_corners([0.0, 0.0], [10.0, 0.0], 4.0),
        [[0.0, 2.0], [10.0, 2.0], [10.0, -2.0], [0.0, -2.0]],
        atol=1e-12,
    )
    rng = np.random.default_rng(15)
    a = rng.uniform(-50, 50, (20, 2))
    b = a + rng.uniform(2, 40, (20, 1)) * np.stack(
        [np.cos(t := rng.uniform(0, 2 * np.pi, 20)), np.sin(t)], axis=1
    )
    c = rect_corners(a, b, 7.0)
    assert c.shape == (20, 4, 2)
    d = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    n = np.stack([-d[:, 1], d[:, 0]], axis=1)
    np.testing.assert_allclose(c[:, 0], a + 3.5 * n, atol=1e-12)
    np.testing.assert_allclose(c[:, 1], b + 3.5 * n, atol=1e-12)
    np.testing.assert_allclose(c[:, 2], b - 3.5 * n, atol=1e-12)
    np.testing.assert_allclose(c[:, 3], a - 3.5 * n, atol=1e-12)
    # Side 0 -> 1 runs a -> b; side 0 -> 3 is the height.
    np.testing.assert_allclose(c[:, 1] - c[:, 0], b - a, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(c[:, 0] - c[:, 3], axis=1), 7.0, rtol=1e-12)
    np.testing.assert_allclose(
        np.einsum("ij,ij->i", c[:, 1] - c[:, 0], c[:, 3] - c[:, 0]), 0.0, atol=1e-9
    )
    # The midpoint of the rectangle is the midpoint of a -> b.
    np.testing.assert_allclose(c.mean(axis=1), 0.5 * (a + b), atol=1e-12)


def test_rect_corners_batch_shapes_and_tiny() -> None:
    a = np.zeros((2, 3, 2))
    b = np.ones((2, 3, 2)) * [5.0, 0.0]
    assert rect_corners(a, b, 2.0).shape == (2, 3, 4, 2)
    assert rect_corners([0.0, 0.0], b, 2.0).shape == (2, 3, 4, 2)
    # Shorter than MIN_RECT_LENGTH: MIN_RECT_LENGTH along +u.
    np.testing.assert_allclose(
        rect_corners([3.0, 3.0], [3.2, 2.9], 2.0),
        [[3.0, 4.0], [3.0 + MIN_RECT_LENGTH, 4.0], [3.0 + MIN_RECT_LENGTH, 2.0], [3.0, 2.0]],
        atol=1e-12,
    )


# ----------------------------------------------------------------------------- Bhattacharyya


def test_bhattacharyya_values() -> None:
    rng = np.random.default_rng(16)
    ref = rng.random(20)
    ref /= ref.sum()
    assert bhattacharyya(ref[None], ref)[0] == pytest.approx(1.0, abs=1e-12)
    # Scale invariance of the (unnormalised) candidate histogram.
    hist = rng.random((5, 20))
    bc = bhattacharyya(hist, ref)
    np.testing.assert_allclose(bhattacharyya(37.5 * hist, ref), bc, rtol=1e-12)
    np.testing.assert_allclose(bhattacharyya(1e-6 * hist, ref), bc, rtol=1e-12)
    assert np.all((bc > 0) & (bc <= 1 + 1e-12))
    # Disjoint supports.
    disjoint = np.zeros(20)
    disjoint[:10] = 1.0
    only_tail = np.zeros(20)
    only_tail[10:] = 0.1
    assert bhattacharyya(disjoint[None], only_tail)[0] == 0.0
    # Hand-computed: p = (0.5, 0.5, 0, 0), q = (0.5, 0, 0.5, 0) -> sqrt(0.25) = 0.5.
    q = np.array([0.5, 0.0, 0.5, 0.0])
    assert bhattacharyya(np.array([[2.0, 2.0, 0.0, 0.0]]), q)[0] == pytest.approx(0.5)


def test_bhattacharyya_empty_histogram_scores_zero_without_warnings() -> None:
    ref = np.full(4, 0.25)
    with np.errstate(all="raise"):
        bc = bhattacharyya(np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]]), ref)
    np.testing.assert_allclose(bc, [0.0, 1.0])


# ----------------------------------------------------------------------------- colour bins


@pytest.mark.parametrize("n", [3, 8])
def test_rgb_bin_formula(n: int) -> None:
    rng = np.random.default_rng(17)
    img = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    img[0, :4] = [[0, 0, 0], [255, 255, 255], [255, 0, 0], [0, 0, 255]]
    binner = get_binner("rgb", rgb_bins=n)
    got = binner(img)
    q = img.astype(np.int64) * n // 256
    want = (q[..., 0] * n + q[..., 1]) * n + q[..., 2]  # (B, G, R)
    np.testing.assert_array_equal(got, want)
    assert got.dtype == np.int32 and got.shape == (20, 30)
    assert binner.n_bins == n**3
    assert got[0, 0] == 0 and got[0, 1] == n**3 - 1
    assert got[0, 2] == (n - 1) * n * n and got[0, 3] == n - 1


def test_hsv_pure_colours_land_in_distinct_bins() -> None:
    # red, yellow, green, cyan, blue, magenta (BGR)
    pure = np.array(
        [[[0, 0, 255], [0, 255, 255], [0, 255, 0], [255, 255, 0], [255, 0, 0], [255, 0, 255]]],
        np.uint8,
    )
    got = get_binner("hsv")(pure)[0]
    # OpenCV hue 0, 30, ..., 150 -> hue bin h * 12 // 180; full saturation -> the top s bin.
    np.testing.assert_array_equal(
        got, [0 * 4 + 3, 2 * 4 + 3, 4 * 4 + 3, 6 * 4 + 3, 8 * 4 + 3, 10 * 4 + 3]
    )
    assert len(set(got.tolist())) == 6
    assert np.all(got < 48)


def test_hsv_grey_and_dark_pixels_use_the_v_bins() -> None:
    binner = get_binner("hsv")
    nh, ns = binner.hs_bins
    pixels = np.array(
        [[[0, 0, 0], [128, 128, 128], [255, 255, 255], [0, 0, 30], [200, 190, 195], [60, 60, 60]]],
        np.uint8,
    )
    got = binner(pixels)[0]
    assert np.all(got >= nh * ns) and np.all(got < binner.n_bins)
    # v bins: black and dark 0, mid grey 2, white and bright grey 3.
    np.testing.assert_array_equal(got - nh * ns, [0, 2, 3, 0, 3, 0])


@pytest.mark.parametrize(
    "kwargs, n_bins",
    [
        ({"colour_space": "rgb"}, 512),
        ({"colour_space": "rgb", "rgb_bins": 3}, 27),
        ({}, 12 * 4 + 4),
        ({"hs_bins": (8, 3), "v_bins": 6}, 30),
        ({"v_bins": 0}, 12 * 4 + 1),
    ],
)
def test_n_bins_bounds_every_bin_index(kwargs, n_bins: int) -> None:
    binner = get_binner(**kwargs)
    assert binner.n_bins == n_bins
    img = np.random.default_rng(18).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    got = binner(img)
    assert got.min() >= 0 and got.max() < n_bins


def test_brightness_change_keeps_hsv_bin_more_often_than_rgb_bin() -> None:
    rng = np.random.default_rng(19)
    hsv = np.stack(
        [rng.integers(0, 180, 2000), rng.integers(150, 256, 2000), rng.integers(150, 256, 2000)],
        axis=-1,
    ).astype(np.uint8)[None]
    bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    hsv_binner, rgb_binner = get_binner("hsv"), get_binner("rgb")
    for factor in (0.6, 0.75, 0.85):
        dim = np.round(bgr * factor).astype(np.uint8)
        kept_hsv = np.mean(hsv_binner(bgr) == hsv_binner(dim))
        kept_rgb = np.mean(rgb_binner(bgr) == rgb_binner(dim))
        # Observed: hsv keeps >= 99.5% (a few hues sit on a bin edge), rgb keeps <= 7%.
        assert kept_hsv >= 0.98
        assert kept_rgb <= 0.2
        assert kept_hsv > kept_rgb + 0.7


@pytest.mark.parametrize(
    "image",
    [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 4), np.uint8), np.zeros((4, 4, 3), np.float32)],
)
def test_binner_rejects_non_bgr_images(image) -> None:
    with pytest.raises(ValueError, match="uint8 BGR"):
        ColourBinner()(image)


@pytest.mark.parametrize("colour_space", ["hsv", "rgb"])
def test_binner_is_a_value_whose_tables_are_fixed_when_built(colour_space) -> None:
    binner = ColourBinner(colour_space, hs_bins=(6, 3))
    same = ColourBinner(colour_space, hs_bins=(6, 3))
    assert binner == same and hash(binner) == hash(same) and {binner: 1}[same] == 1
    assert binner != ColourBinner(colour_space, hs_bins=(6, 2), rgb_bins=4)
    fields = {f.name for f in dataclasses.fields(ColourBinner)}
    assert set(vars(binner)) == fields
    bgr = np.random.default_rng(0).integers(0, 256, (12, 16, 3), dtype=np.uint8)
    a, b = np.array([[1.0, 2.0]]), np.array([[14.0, 9.0]])
    tables = binner.tables
    for backend in ["numpy"] + ["numba"] * HAVE_NUMBA:
        rect_histograms(binner.frame(bgr), binner.n_bins, a, b, 5.0, backend=backend)
    binner(bgr)
    # Using it wrote nothing into it: no cache, the same tables.
    assert set(vars(binner)) == fields and binner.tables is tables
    assert tables.mode == (0 if colour_space == "rgb" else 1)
    assert not any(t.flags.writeable for t in tables[1:])
    with pytest.raises(dataclasses.FrozenInstanceError):
        binner.colour_space = "rgb"
    other = dataclasses.replace(binner, colour_space="hsv" if colour_space == "rgb" else "rgb")
    assert other.tables.mode != tables.mode
    # Equal binners share their read-only tables (built once per parameters, not per view).
    assert same.tables is tables
    assert ColourBinner(colour_space, hs_bins=(6, 3), min_value=41).tables is not tables


# ----------------------------------------------------------------------------- the model

SCENE_A = np.array([30.0, 30.0])
SCENE_B = np.array([80.0, 60.0])
SCENE_C = np.array([120.0, 95.0])
BAR_PX = 12


@pytest.fixture(scope="module")
def scene() -> np.ndarray:
    """Blue bar A -> B and orange bar B -> C (12 px, cv2.line) on grey and green blocks."""
    rng = np.random.default_rng(0)
    height, width = 120, 160
    shape = (height // 4, width // 4)
    grey = rng.integers(30, 220, shape)
    green = np.stack(
        [rng.integers(0, 90, shape), rng.integers(100, 230, shape), rng.integers(0, 90, shape)], -1
    )
    blocks = np.where(
        (rng.random(shape) < 0.5)[..., None], green, np.repeat(grey[..., None], 3, -1)
    )
    img = cv2.resize(blocks.astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST)
    pa, pb, pc = (tuple(int(v) for v in p) for p in (SCENE_A, SCENE_B, SCENE_C))
    cv2.line(img, pa, pb, (255, 0, 0), BAR_PX)
    cv2.line(img, pb, pc, (0, 140, 255), BAR_PX)
    return np.ascontiguousarray(img)


def scene_model(img: np.ndarray, colour_space: str, end_cap: bool) -> AppearanceModel:
    return AppearanceModel.from_frame(
        img,
        np.stack([SCENE_A, SCENE_B, SCENE_C]),
        (-1, 0, 1),
        binner=get_binner(colour_space),
        arm_height=10.0,
        likelihood_lambda=20.0,
        end_cap=end_cap,
        end_cap_length=8.0,
        end_cap_weight=20.0,
    )


OFFSETS = np.array([-16.0, -12.0, -8.0, -4.0, -2.0, 0.0, 2.0, 4.0, 8.0, 12.0, 16.0])
TRUE = int(np.flatnonzero(OFFSETS == 0)[0])


def candidates() -> tuple[np.ndarray, np.ndarray]:
    d = (SCENE_C - SCENE_B) / np.linalg.norm(SCENE_C - SCENE_B)
    n = np.array([-d[1], d[0]])
    return SCENE_C + OFFSETS[:, None] * d, SCENE_C + OFFSETS[:, None] * n


@pytest.mark.parametrize("colour_space", ["rgb", "hsv"])
@pytest.mark.parametrize("end_cap", [False, True])
def test_true_joint_scores_highest_along_and_across(scene, colour_space, end_cap) -> None:
    model = scene_model(scene, colour_space, end_cap)
    bins = model.binner(scene)
    along, across = candidates()
    visible = np.ones(len(OFFSETS), bool)
    ll_along = model.log_likelihood(bins, 2, SCENE_B, along, visible)
    ll_across = model.log_likelihood(bins, 2, SCENE_B, across, visible)
    # The true rectangle is the reference itself: BC = 1, and its cap sees no orange.
    assert ll_along[TRUE] == pytest.approx(0.0, abs=1e-9)
    assert ll_across[TRUE] == pytest.approx(0.0, abs=1e-9)
    assert np.all(ll_along <= 1e-9) and np.all(ll_across <= 1e-9)
    # Nothing beats it; it may tie with a candidate inside the bar's 6 px round end.
    assert ll_along[TRUE] >= ll_along.max() - 1e-9
    assert ll_across[TRUE] >= ll_across.max() - 1e-9
    # Overshooting into the background, or sliding off the bar sideways, costs.
    assert np.all(ll_along[np.abs(OFFSETS) >= 8][OFFSETS[np.abs(OFFSETS) >= 8] > 0] < -0.3)
    assert np.all(ll_across[np.abs(OFFSETS) >= 4] < -0.2)
    assert np.all(np.diff(ll_across[TRUE:]) < 0) and np.all(np.diff(ll_across[: TRUE + 1]) > 0)


@pytest.mark.parametrize("colour_space", ["rgb", "hsv"])
def test_end_cap_penalises_stopping_short(scene, colour_space) -> None:
    along, _ = candidates()
    visible = np.ones(len(OFFSETS), bool)
    short = OFFSETS <= -4  # rectangles ending 4..16 px before C, inside the orange bar
    plain = scene_model(scene, colour_space, end_cap=False)
    capped = scene_model(scene, colour_space, end_cap=True)
    bins = plain.binner(scene)
    ll_plain = plain.log_likelihood(bins, 2, SCENE_B, along, visible)
    ll_capped = capped.log_likelihood(bins, 2, SCENE_B, along, visible)
    # Without the cap a shorter limb matches the normalised histogram just as well: the
    # foreshortening ambiguity.
    np.testing.assert_allclose(ll_plain[short], ll_plain[TRUE], atol=0.05)
    # With the cap it sees orange beyond its end and scores far lower than the true joint.
    assert np.all(ll_capped[short] < ll_capped[TRUE] - 5.0)
    assert np.all(np.diff(ll_capped[: TRUE + 1]) >= 0)
    # The cap only subtracts, and not where it sees background.
    assert np.all(ll_capped <= ll_plain + 1e-12)
    np.testing.assert_allclose(ll_capped[OFFSETS >= 4], ll_plain[OFFSETS >= 4], atol=1e-9)


def test_invisible_particles_get_minus_inf(scene) -> None:
    model = scene_model(scene, "hsv", end_cap=True)
    bins = model.binner(scene)
    along, _ = candidates()
    visible = np.arange(len(OFFSETS)) % 2 == 0
    ll = model.log_likelihood(bins, 2, SCENE_B, along, visible)
    assert np.all(ll[~visible] == -np.inf)
    assert np.all(np.isfinite(ll[visible]))
    # A single (2,) joint position works too.
    one = model.log_likelihood(bins, 2, SCENE_B, SCENE_C, np.array([True]))
    assert one.shape == (1,) and one[0] == pytest.approx(0.0, abs=1e-9)


def test_root_patch_scores_highest_at_the_root(scene) -> None:
    model = scene_model(scene, "rgb", end_cap=True)
    bins = model.binner(scene)
    d = (SCENE_B - SCENE_A) / np.linalg.norm(SCENE_B - SCENE_A)
    n = np.array([-d[1], d[0]])
    cands = np.concatenate([SCENE_A + OFFSETS[:, None] * d, SCENE_A + OFFSETS[:, None] * n])
    ll = model.log_likelihood(bins, 0, SCENE_B, cands, np.ones(len(cands), bool), root=True)
    assert ll[TRUE] == pytest.approx(0.0, abs=1e-9)
    assert ll[TRUE] >= ll.max() - 1e-9
    assert np.all(ll[np.abs(np.concatenate([OFFSETS, OFFSETS])) >= 8] < -1.0)


def test_references_are_normalised_and_offimage_reference_is_rejected(scene) -> None:
    model = scene_model(scene, "hsv", end_cap=False)
    assert sorted(model.refs) == [0, 1, 2]
    for ref in model.refs.values():
        assert ref.shape == (model.binner.n_bins,)
        assert ref.sum() == pytest.approx(1.0) and ref.min() >= 0
    with pytest.raises(ValueError, match="joint 2"):
        AppearanceModel.from_frame(
            scene,
            np.array([[30.0, 30.0], [-400.0, -400.0], [-500.0, -300.0]]),
            (-1, 0, 1),
            binner=ColourBinner("hsv"),
            arm_height=10.0,
            likelihood_lambda=20.0,
            end_cap=False,
            end_cap_length=8.0,
            end_cap_weight=20.0,
        )


def test_models_and_frames_share_no_bin_cache(scene) -> None:
    first = scene_model(scene, "hsv", end_cap=False)
    second = scene_model(scene, "hsv", end_cap=False)
    replaced = dataclasses.replace(first, backend="numba")
    caches = [first.bin_cache, second.bin_cache, replaced.bin_cache]
    assert len({id(c) for c in caches}) == 3
    assert "bin_cache" not in repr(first)
    with pytest.raises(dataclasses.FrozenInstanceError):
        first.bin_cache = BinCache()
    # Each cache counts its own generations and keeps its own buffers; one model's frames
    # reuse its buffer.
    frames = [c.take(scene.shape[:2]) for c in caches]
    assert [g for _, g in frames] == [1, 1, 1]
    assert len({id(buffer) for buffer, _ in frames}) == 3
    buffer, generation = first.bin_cache.take(scene.shape[:2])
    assert buffer is frames[0][0] and generation == 2
    if HAVE_NUMBA:
        one = replaced.frame_bins(scene)
        assert one.buffer is replaced.frame_bins(scene).buffer
        assert one.buffer is not second.frame_bins(scene).buffer
    # A binner's frames without a cache get a buffer of their own.
    assert first.binner.frame(scene).buffer is not first.binner.frame(scene).buffer


# ----------------------------------------------------------------------------- thread settings

#: Run in a fresh interpreter without OMP_WAIT_POLICY: importing the likelihood (and the CLI)
#: changes no environment variable; the first parallel rect_histograms call sets the policy.
#: The third-party modules come first: importing cv2 sets LD_LIBRARY_PATH.
_IMPORT_AND_SHARE = """
import json, os
import cv2, numba, numpy as np
before = dict(os.environ)
import jcmm_viz.cli.main
from jcmm_viz import likelihood
imported = dict(os.environ)
bins = np.zeros((20, 30), np.int32)
a = np.zeros((likelihood.PARALLEL_MIN_RECTANGLES, 2))
likelihood.rect_histograms(bins, 1, a, a + 10.0, 4.0, backend="numba")
print(json.dumps([imported == before, os.environ.get("OMP_WAIT_POLICY")]))
"""


@pytest.mark.skipif(not HAVE_NUMBA, reason="no numba")
def test_importing_changes_no_environment_and_sharing_sets_the_wait_policy() -> None:
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    done = subprocess.run(
        [sys.executable, "-c", _IMPORT_AND_SHARE], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.splitlines()[-1]) == [True, "PASSIVE"]


def test_configure_threads_keeps_the_users_wait_policy(monkeypatch) -> None:
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    configure_threads()
    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE"
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    configure_threads()
    assert os.environ["OMP_WAIT_POLICY"] == "ACTIVE"


def test_the_cli_configures_threads_before_any_command(monkeypatch) -> None:
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    result = CliRunner().invoke(cli, ["synth", "--help"])  # the group callback still runs
    assert result.exit_code == 0, result.output
    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE"
