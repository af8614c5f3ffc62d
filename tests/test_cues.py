"""What the likelihood sees besides the colours (jcmm_viz.cues): the pyramid level a frame is
scored at (exact scales, sizes and the pixel-centre mapping against OpenCV's INTER_AREA), the
background of a static camera (the median of sampled frames, known where 3 in 4 agree), the
foreground bin (numpy and on-demand numba bins identical; the threshold exact at its
boundary), the frames sampled for it, the root tracked on a clip that needs it, and a
rendered two-view clip tracked with each cue on and off.

Every clip is rendered here; the whole file runs in a few seconds.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from conftest import CLIP_SIZE, two_view_sidecar

from jcmm_viz import synth
from jcmm_viz.cli.track import format_table
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.cues import (
    NETWORK_MAX_FRAMES,
    STABLE_SHARE,
    Background,
    ForegroundBinner,
    _batcher_pairs,
    _selection_network,
    downscale,
    learn_background,
    level_size,
    median_frame,
    pyramid_scale,
    sample_indices,
    to_level,
)
from jcmm_viz.errors import TrackingError
from jcmm_viz.filters import ArmModel
from jcmm_viz.likelihood import (
    PARALLEL_MIN_RECTANGLES,
    BackgroundTest,
    ColourBinner,
    FrameBins,
    rect_histograms,
)
from jcmm_viz.pipeline import ROOT_MOVES_MM, clip_config, learn_backgrounds, root_moves, run
from jcmm_viz.skeleton import Skeleton

# ---------------------------------------------------------------------------------------------
# The pyramid level


@pytest.mark.parametrize(
    "size, max_side, scale",
    [
        ((1920, 1080), 1024, 0.5),
        ((1080, 1920), 1024, 0.5),  # the longer side, whichever it is
        ((1920, 1080), 960, 0.5),  # at most: 960 is enough
        ((1920, 1080), 959, 0.25),
        ((1920, 1080), 480, 0.25),
        ((640, 480), 1024, 1.0),
        ((1024, 768), 1024, 1.0),
        ((1025, 768), 1024, 0.5),
        ((1920, 1080), 0, 1.0),  # 0: always full resolution
        ((640, 480), 1, 1 / 512),  # down to a side of about 1 px, never below
    ],
)
def test_pyramid_scale_exact_values(size, max_side, scale) -> None:
    assert pyramid_scale(size, max_side) == scale


def test_pyramid_scale_refuses_a_negative_side() -> None:
    with pytest.raises(ValueError, match="max_side must be >= 0, got -1"):
        pyramid_scale((640, 480), -1)


@pytest.mark.parametrize(
    "size, scale, expected",
    [
        ((1920, 1080), 0.5, (960, 540)),
        ((1920, 1080), 0.25, (480, 270)),
        ((640, 480), 1.0, (640, 480)),
        ((3, 2), 0.25, (1, 1)),  # never empty
    ],
)
def test_level_size_and_downscale_agree(size, scale, expected) -> None:
    assert level_size(size, scale) == expected
    image = np.zeros((size[1], size[0], 3), np.uint8)
    assert downscale(image, scale).shape == (expected[1], expected[0], 3)


def test_downscale_at_1_is_the_frame_itself() -> None:
    image = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    assert downscale(image, 1.0) is image
    uv = np.array([[1.5, 2.0]])
    assert to_level(uv, 1.0) is uv


def test_downscale_by_2_averages_each_2x2_block() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (6, 8, 3), dtype=np.uint8)
    half = downscale(image, 0.5)
    np.testing.assert_array_equal(half, cv2.resize(image, (4, 3), interpolation=cv2.INTER_AREA))
    block = image[2:4, 4:6].astype(np.float64).mean(axis=(0, 1))
    np.testing.assert_array_equal(half[1, 2], np.floor(block + 0.5).astype(np.uint8))


@pytest.mark.parametrize("u, v", [(0, 0), (1, 0), (6, 3), (7, 9), (31, 23), (30, 22)])
def test_a_bright_pixel_lands_where_to_level_says(u, v) -> None:
    """INTER_AREA by 2: full-resolution pixel (u, v) is in the level pixel whose block holds
    it, the nearest integer to (u + 0.5) / 2 - 0.5 (u / 2 - 0.25: never a tie)."""
    image = np.zeros((24, 32, 3), np.uint8)
    image[v, u] = 200
    level = downscale(image, 0.5)
    expected = to_level(np.array([u, v], np.float64), 0.5)
    np.testing.assert_array_equal(expected, [(u + 0.5) * 0.5 - 0.5, (v + 0.5) * 0.5 - 0.5])
    brightest = np.unravel_index(np.argmax(level[..., 0]), level.shape[:2])[::-1]
    assert brightest == tuple(int(c) for c in np.rint(expected)) == (u // 2, v // 2)
    assert level[v // 2, u // 2, 0] == 50  # a quarter of the block


def test_to_level_maps_a_blocks_centre_onto_its_pixel_and_back() -> None:
    # Block (x, y) of 2^k pixels spans u = 2^k x .. 2^k x + 2^k - 1: its centre goes to x.
    for scale in (0.5, 0.25, 0.125):
        n = round(1 / scale)
        x = np.arange(5, dtype=np.float64)
        centres = np.stack([n * x + (n - 1) / 2, n * x + (n - 1) / 2], axis=-1)
        np.testing.assert_array_equal(to_level(centres, scale), np.stack([x, x], axis=-1))
        uv = np.array([[-0.5, -0.5], [639.5, 479.5], [12.25, 3.0]])
        back = (to_level(uv, scale) + 0.5) / scale - 0.5
        np.testing.assert_allclose(back, uv, rtol=0, atol=1e-12)
    # The image's edges stay its edges: -0.5 .. W - 0.5 at every level.
    np.testing.assert_array_equal(to_level(np.array([-0.5, 639.5]), 0.5), [-0.5, 319.5])


# ---------------------------------------------------------------------------------------------
# The frames a background is learnt from


@pytest.mark.parametrize(
    "frames, count, expected",
    [
        (10, 4, (0, 3, 6, 9)),
        (100, 5, (0, 25, 50, 74, 99)),  # round half to even: 24.75 -> 25, 74.25 -> 74
        (5, 10, (0, 1, 2, 3, 4)),  # fewer frames than asked: all of them
        (5, 5, (0, 1, 2, 3, 4)),
        (7, 1, (0,)),
        (0, 5, ()),
        (5, 0, ()),
    ],
)
def test_sample_indices(frames, count, expected) -> None:
    assert sample_indices(frames, count) == expected


def test_sample_indices_spread_over_the_clip_with_both_ends() -> None:
    indices = sample_indices(1000, 25)
    assert len(indices) == 25 and indices[0] == 0 and indices[-1] == 999
    steps = np.diff(indices)
    assert steps.min() >= 41 and steps.max() <= 42  # 999 / 24 = 41.6
    assert all(isinstance(i, int) for i in indices)


# ---------------------------------------------------------------------------------------------
# The background of a static camera


def _scene(seed: int = 1, size: tuple[int, int] = (32, 24)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 230, (size[1], size[0], 3), dtype=np.uint8)


def _with_blob(image: np.ndarray, x: int, y: int, side: int = 4) -> np.ndarray:
    out = image.copy()
    out[y : y + side, x : x + side] = (250, 240, 245)
    return out


def test_the_median_of_frames_with_a_moving_blob_is_the_clean_background() -> None:
    scene = _scene()
    frames = [_with_blob(scene, 4 * (i % 8), 4 * (i // 8)) for i in range(20)]
    background = learn_background(frames, threshold=25)
    np.testing.assert_array_equal(background.image, scene)
    assert background.image.flags.c_contiguous
    # Each pixel is under the blob in at most 1 of 20 frames: known everywhere.
    assert background.known.dtype == bool and background.known.all()
    # The same without the known count.
    np.testing.assert_array_equal(median_frame(frames), scene)


def test_median_frame_is_the_lower_median() -> None:
    frames = [np.full((2, 3, 3), v, np.uint8) for v in (9, 1, 5, 7)]
    np.testing.assert_array_equal(median_frame(frames), np.full((2, 3, 3), 5, np.uint8))
    frames[0][0, 0, 1] = 0  # per pixel and channel: (0, 1, 5, 7) -> 1
    assert median_frame(frames)[0, 0].tolist() == [5, 1, 5]


@pytest.mark.parametrize("stays, known", [(5, True), (6, False), (14, False), (15, True)])
def test_known_is_false_where_the_blob_stays_more_than_a_quarter(stays, known) -> None:
    """20 frames: known where at least 15 (STABLE_SHARE) agree with the median; a blob in
    5 of them leaves 15, in 6 only 14. In 10 or more the median is the blob itself, and in
    15 or more the blob is "known" background: what rests for 3 in 4 of the frames is."""
    assert STABLE_SHARE == 0.75
    scene = _scene(2)
    frames = [_with_blob(scene, 8, 8) if i < stays else scene.copy() for i in range(20)]
    background = learn_background(frames, threshold=25)
    blob = np.zeros(scene.shape[:2], bool)
    blob[8:12, 8:12] = True
    assert (background.known[blob] == known).all()
    assert background.known[~blob].all()
    if stays < 10:
        np.testing.assert_array_equal(background.image, scene)
    else:
        assert (background.image[blob] == (250, 240, 245)).all()


@pytest.mark.parametrize("share, stays", [(0.75, 8), (0.3, 8), (0.75, 14), (0.3, 14)])
def test_a_lower_share_knows_more_and_takes_what_rested_for_background(share, stays) -> None:
    """20 frames, a blob in ``stays`` of them: the median is the scene while it stays under
    10, the blob from then on. Known where ``ceil(20 share)`` agree with the median (15 at
    0.75, 6 at 0.3): at 0.3 the scene is known under a blob of 8 frames, where 0.75 knows
    nothing, and a blob of 14 is known as background (a ghost), where 0.75 knows nothing."""
    scene = _scene(2)
    frames = [_with_blob(scene, 8, 8) if i < stays else scene.copy() for i in range(20)]
    background = learn_background(frames, threshold=25, stable_share=share)
    blob = np.zeros(scene.shape[:2], bool)
    blob[8:12, 8:12] = True
    assert background.known[~blob].all()
    assert (background.known[blob] == (share == 0.3)).all()
    if share == 0.3:
        ghost = stays >= 10
        assert (background.image[blob] == (250, 240, 245)).all() == ghost
        np.testing.assert_array_equal(background.image[~blob], scene[~blob])
    with pytest.raises(ValueError, match="stable_share"):
        learn_background(frames, threshold=25, stable_share=0.0)


def test_known_allows_noise_up_to_the_threshold() -> None:
    scene = _scene(3).astype(np.int16)
    rng = np.random.default_rng(4)
    frames = [np.clip(scene + rng.integers(-5, 6, scene.shape), 0, 255).astype(np.uint8)]
    frames += [
        np.clip(scene + rng.integers(-5, 6, scene.shape), 0, 255).astype(np.uint8) for _ in range(8)
    ]
    assert learn_background(frames, threshold=10).known.all()
    # A threshold tighter than the noise: the median's own neighbours disagree.
    assert not learn_background(frames, threshold=1).known.all()


def _plain_background(frames, threshold):
    """learn_background written plainly: a full sort's lower median, int16 differences."""
    stack = np.stack(frames)
    median = np.sort(stack, axis=0)[(len(stack) - 1) // 2]
    diff = np.abs(stack.astype(np.int16) - median.astype(np.int16)).max(axis=3)
    return median, (diff <= threshold).sum(axis=0) >= STABLE_SHARE * len(stack)


@pytest.mark.parametrize("count, threshold", [(25, 25.0), (24, 25.5), (4, 1.0), (1, 255.0)])
def test_learn_background_equals_the_plain_formulation(count, threshold) -> None:
    """The partition and the uint8 differences give the sort's and int16's result, bit for
    bit: random frames (extremes 0 and 255 included), even and odd counts, fractional
    thresholds."""
    rng = np.random.default_rng(count)
    base = rng.integers(0, 256, (17, 23, 3), dtype=np.uint8)
    frames = [
        np.where(rng.random((17, 23, 1)) < 0.3, rng.integers(0, 256, (17, 23, 3)), base).astype(
            np.uint8
        )
        for _ in range(count)
    ]
    frames[0][0, 0] = (0, 255, 0)
    image, known = _plain_background(frames, threshold)
    learnt = learn_background(frames, threshold)
    assert learnt.image.tobytes() == image.tobytes() and learnt.image.dtype == np.uint8
    np.testing.assert_array_equal(learnt.known, known)
    assert 0 < known.sum() < known.size or count == 1


@pytest.mark.parametrize("count", [*range(1, 34), NETWORK_MAX_FRAMES, NETWORK_MAX_FRAMES + 1])
def test_median_frame_is_the_sorts_lower_median_for_every_count(count) -> None:
    """The selection network (up to NETWORK_MAX_FRAMES frames) and the partition beyond it
    give a full sort's lower median, bit for bit, with ties and the extremes 0 and 255; the
    result is a new array even when it is one of the frames."""
    rng = np.random.default_rng(100 + count)
    frames = [rng.integers(0, 256, (5, 7, 3), dtype=np.uint8) for _ in range(count)]
    for f in frames[::3]:
        f[...] = f // 64 * 85  # ties: values 0, 85, 170, 255
    wanted = np.sort(np.stack(frames), axis=0)[(count - 1) // 2]
    before = [f.copy() for f in frames]
    median = median_frame(frames)
    assert median.dtype == np.uint8 and median.flags.c_contiguous
    assert median.tobytes() == wanted.tobytes()
    median[...] = 7
    for f, b in zip(frames, before, strict=True):
        np.testing.assert_array_equal(f, b)


def test_the_selection_network_is_pruned_to_the_median() -> None:
    """25 frames (the default): 202 image-wide min/max operations, where Batcher's full
    sorting network on 32 wires has 191 comparators (382 operations)."""
    comparators, out = _selection_network(25)
    assert 0 <= out < 25
    assert len(_batcher_pairs(32)) == 191
    assert sum(keep_min + keep_max for _, _, keep_min, keep_max in comparators) == 202


@pytest.mark.parametrize(
    "frames, message",
    [
        ([], "got none"),
        ([np.zeros((4, 5), np.uint8)], "expected \\(H, W, 3\\) uint8 BGR frames"),
        ([np.zeros((4, 5, 3), np.float32)], "got float32 frames"),
        ([np.zeros((4, 5, 4), np.uint8)], "of shape \\(4, 5, 4\\)"),
        ([np.zeros((4, 5, 3), np.uint8), np.zeros((4, 6, 3), np.uint8)], "of one size"),
    ],
)
def test_learn_background_refuses_what_is_not_bgr_frames(frames, message) -> None:
    with pytest.raises(ValueError, match=message):
        learn_background(frames, threshold=25)
    with pytest.raises(ValueError, match=message):
        median_frame(frames)


def test_a_given_image_is_known_everywhere_and_scales_like_a_frame() -> None:
    scene = _scene(5, (8, 6))
    given = Background.of_image(scene[:, :, :])
    assert given.known.shape == (6, 8) and given.known.all()
    np.testing.assert_array_equal(given.image, scene)
    assert given.scaled(1.0) is given
    half = given.scaled(0.5)
    np.testing.assert_array_equal(
        half.image, cv2.resize(scene, (4, 3), interpolation=cv2.INTER_AREA)
    )
    assert half.known.all()
    # Known at a level where all of its block was: one unknown pixel unknows its block.
    known = np.ones((6, 8), bool)
    known[3, 5] = False
    half = Background(scene, known).scaled(0.5)
    expected = np.ones((3, 4), bool)
    expected[1, 2] = False
    np.testing.assert_array_equal(half.known, expected)
    # A strided view is made contiguous (the kernel reads it flat).
    assert Background.of_image(scene[:, ::2]).image.flags.c_contiguous


# ---------------------------------------------------------------------------------------------
# The foreground bin


COLOUR = ColourBinner("hsv", 8, (12, 4), 4)
THRESHOLD = 25


def _frame_and_background(seed: int = 6):
    """A 24x32 frame; its background equals it except for pixels set at exact distances."""
    rng = np.random.default_rng(seed)
    background = rng.integers(40, 200, (24, 32, 3), dtype=np.uint8)
    frame = background.copy()
    frame[0, 0] += np.uint8(THRESHOLD)  # every channel exactly at the threshold: background
    frame[0, 1, 1] += np.uint8(THRESHOLD + 1)  # one channel past it: foreground
    frame[0, 2, 2] -= np.uint8(THRESHOLD)  # below, at it: background
    frame[0, 3, 0] -= np.uint8(THRESHOLD + 1)  # below, past it: foreground
    frame[10:14, 10:20] = (20, 30, 220)  # an arm
    known = np.ones((24, 32), bool)
    known[20:, :8] = False  # never background, even where the frame is the background
    return frame, Background(background, known)


def test_foreground_is_exact_at_the_threshold() -> None:
    frame, background = _frame_and_background()
    binner = ForegroundBinner(COLOUR, background, THRESHOLD)
    fg = binner.foreground(frame)
    assert fg.dtype == bool and fg.shape == (24, 32)
    assert fg[0, :4].tolist() == [False, True, False, True]
    assert fg[10:14, 10:20].all()
    assert fg[20:, :8].all()  # unknown: foreground
    expected = np.zeros((24, 32), bool)
    expected[0, [1, 3]] = True
    expected[10:14, 10:20] = True
    expected[20:, :8] = True
    np.testing.assert_array_equal(fg, expected)


def test_the_background_bin_is_the_last_and_the_rest_keep_their_colour() -> None:
    frame, background = _frame_and_background()
    binner = ForegroundBinner(COLOUR, background, THRESHOLD)
    assert binner.n_bins == COLOUR.n_bins + 1 == 53
    assert binner.background_bin == binner.n_bins - 1 == COLOUR.n_bins
    assert binner.tables is COLOUR.tables
    bins = binner(frame)
    assert bins.dtype == np.int64 and bins.shape == (24, 32)
    fg = binner.foreground(frame)
    assert (bins[~fg] == binner.background_bin).all()
    np.testing.assert_array_equal(bins[fg], COLOUR(frame)[fg])
    assert (COLOUR(frame) < COLOUR.n_bins).all()  # no colour falls in the background bin


def test_numba_frame_bins_equal_the_numpy_bins() -> None:
    frame, background = _frame_and_background()
    binner = ForegroundBinner(COLOUR, background, THRESHOLD)
    expected = binner(frame)
    lazy = binner.frame(frame)
    assert isinstance(lazy, FrameBins)
    # Nothing is binned, or compared with the background, before a rectangle reaches it.
    assert (lazy.known_bins() == -1).all()
    # A small rectangle over the arm's end bins its own pixels only, those of the
    # background into the last bin, the arm's by colour.
    height, width = frame.shape[:2]
    small = rect_histograms(
        lazy, binner.n_bins, np.array([[7.0, 12.0]]), np.array([[16.0, 12.0]]), 6.0
    )
    known = lazy.known()
    assert 0 < known.sum() < 100
    np.testing.assert_array_equal(lazy.known_bins()[known], expected[known])
    assert small[0, binner.background_bin] > 0 and small[0, : binner.background_bin].sum() > 0
    # One rectangle over the whole image bins every other pixel, on demand.
    a = np.array([[-1.0, (height - 1) / 2]])
    b = np.array([[width + 1.0, (height - 1) / 2]])
    hist = rect_histograms(lazy, binner.n_bins, a, b, height + 2.0)
    np.testing.assert_array_equal(lazy.known_bins(), expected)
    np.testing.assert_array_equal(lazy.full(), expected)
    # ... and the histograms are the bin image's, bit for bit, on either backend.
    for backend in ("numba", "numpy"):
        whole = rect_histograms(expected, binner.n_bins, a, b, height + 2.0, backend=backend)
        assert whole.tobytes() == hist.tobytes()
    assert hist[0, binner.background_bin] > 0


@pytest.mark.parametrize("colour_space", ["hsv", "rgb"])
def test_the_kernels_foreground_test_equals_the_whole_frame_bins(colour_space) -> None:
    """Many random rectangles (serial and shared among threads) over a frame half of which
    is its background give, with the foreground test done where each pixel is first binned,
    the histograms of the whole-frame bins (ForegroundBinner.__call__), bit for bit, and each
    touched pixel the whole frame's bin."""
    rng = np.random.default_rng(11)
    height, width = 96, 128
    background = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    noise = rng.integers(-40, 41, (height, width, 3))
    frame = np.clip(background.astype(int) + noise, 0, 255).astype(np.uint8)
    frame[:, width // 2 :] = rng.integers(0, 256, (height, width - width // 2, 3))
    known = rng.random((height, width)) < 0.9
    binner = ForegroundBinner(
        ColourBinner(colour_space, 4, (8, 3), 3), Background(background, known), 30
    )
    whole = binner(frame)
    assert 0.2 < (whole == binner.background_bin).mean() < 0.5
    for m in (50, PARALLEL_MIN_RECTANGLES):
        a = rng.uniform(-10, [width + 10, height + 10], (m, 2))
        b = a + rng.uniform(-40, 40, (m, 2))
        lazy = binner.frame(frame)
        got = rect_histograms(lazy, binner.n_bins, a, b, 6.0, backend="numba")
        want = rect_histograms(whole, binner.n_bins, a, b, 6.0, backend="numba")
        assert got.tobytes() == want.tobytes()
        touched = lazy.known()
        assert 0 < touched.mean() <= 1
        np.testing.assert_array_equal(lazy.known_bins()[touched], whole[touched])


def test_foreground_binner_refusals() -> None:
    frame, background = _frame_and_background()
    binner = ForegroundBinner(COLOUR, background, THRESHOLD)
    small = frame[:12]
    for call in (binner, binner.frame, binner.foreground):
        with pytest.raises(ValueError, match="a 32x12 frame against a 32x24 background"):
            call(small)
    with pytest.raises(ValueError, match="an \\(H, W, 3\\) uint8 BGR image"):
        ForegroundBinner(COLOUR, Background(background.image[..., 0], background.known), 25)
    with pytest.raises(ValueError, match="an \\(H, W, 3\\) uint8 BGR image"):
        ForegroundBinner(COLOUR, Background(background.image.astype(float), background.known), 25)
    with pytest.raises(ValueError, match="known mask must be \\(H, W\\) bool"):
        ForegroundBinner(COLOUR, Background(background.image, background.known[:4]), 25)
    with pytest.raises(ValueError, match="known mask must be \\(H, W\\) bool"):
        ForegroundBinner(COLOUR, Background(background.image, background.known.astype(int)), 25)
    with pytest.raises(ValueError, match="threshold must be > 0, got 0"):
        ForegroundBinner(COLOUR, background, 0)
    # The background is frozen: the binner keeps what it was given.
    assert not binner.background.flags.writeable and not binner.known.flags.writeable
    # A frame's background test is of the frame's size.
    test = BackgroundTest(binner.background, binner.known, THRESHOLD, binner.background_bin)
    with pytest.raises(ValueError, match="the background test must be of the frame's size"):
        FrameBins(COLOUR, small, background=test)


# ---------------------------------------------------------------------------------------------
# The frames sampled from a clip


def test_sampled_frames_are_the_clips_frames_bit_for_bit(make_clip) -> None:
    files = make_clip(8)
    clip = load_clip(files.video)
    every = dict(clip.frames())
    got = list(clip.sampled_frames(0, [6, 1, 3, 3]))
    assert [i for i, _ in got] == [1, 3, 6]  # ascending, once each
    for index, image in got:
        assert image.tobytes() == every[index].tobytes()
    assert list(clip.sampled_frames(0, [])) == []
    for bad in ([-1], [8], [0, 9]):
        with pytest.raises(ValueError, match="not within the clip"):
            list(clip.sampled_frames(0, bad))


def test_sampled_frames_honour_a_views_frame_offset(make_clip, tmp_path: Path) -> None:
    files = make_clip(8)
    sidecar = two_view_sidecar(
        files, tmp_path, second={"frame_offset": 3}, ground_truth=files.data["ground_truth"][:5]
    )
    clip = load_clip(sidecar)
    assert clip.frame_count == 5
    views = dict(clip.view_frames())
    file_frames = dict(load_clip(files.video).frames())
    got = dict(clip.sampled_frames(1, [0, 2, 4]))
    assert sorted(got) == [0, 2, 4]
    for index, image in got.items():
        assert image.tobytes() == views[index][1].tobytes() == file_frames[index + 3].tobytes()
    with pytest.raises(ValueError, match="frames 0..5 are not within the clip"):
        list(clip.sampled_frames(1, [0, 5]))


# ---------------------------------------------------------------------------------------------
# The root tracked when it moves


def test_for_clip_tracks_a_moving_root() -> None:
    robust = preset("robust")
    assert not robust.track_root and robust.track_moving_root
    assert robust.for_clip(False) is robust
    applied = robust.for_clip(True)
    assert applied.track_root and applied.root_sigma == robust.moving_root_sigma
    assert applied == robust.replace(
        track_root=True,
        root_sigma=robust.moving_root_sigma,
        root_max_step=robust.moving_root_max_step,
        root_follow_flow=robust.moving_root_follow_flow,
    )
    assert applied.root_follow_flow and not robust.root_follow_flow
    assert applied.for_clip(True) == applied  # idempotent
    # The paper preset does not: unchanged whatever the clip.
    paper = preset("paper")
    assert not paper.track_moving_root
    assert paper.for_clip(True) is paper
    # Nor does a configuration that turns it off.
    off = robust.replace(track_moving_root=False)
    assert off.for_clip(True) is off
    # A root tracked already keeps its own sigma when the clip does not call for more.
    held = robust.replace(track_root=True, root_sigma=12.0)
    assert held.for_clip(False).root_sigma == 12.0


def _gt_clip(root_path_mm: list[float], views: int = 1):
    skeleton = Skeleton.from_names(["shoulder", "elbow", "wrist"], [None, "shoulder", "elbow"])
    gt = np.zeros((len(root_path_mm), 3, 3))
    gt[:, 0, 0] = root_path_mm
    gt[:, 1, 2] = 300.0
    gt[:, 2, 2] = 600.0
    return SimpleNamespace(ground_truth=gt, skeleton=skeleton, views=(None,) * views, fps=25.0)


def test_root_moves_past_the_bound_only() -> None:
    assert ROOT_MOVES_MM == 50.0
    assert not root_moves(_gt_clip([0.0, 10.0, 50.0, 20.0]))  # 50 mm: not more than it
    assert root_moves(_gt_clip([0.0, 10.0, 50.5, 20.0]))
    assert root_moves(_gt_clip([100.0, 100.0, 49.0]))  # from frame 0's position, either way
    assert not root_moves(_gt_clip([0.0]))
    clip = _gt_clip([0.0, 80.0, 10.0])
    clip.ground_truth[1] = np.nan  # an unknown frame is no movement
    assert not root_moves(clip)
    # The driver applies it: a static one-view clip keeps its held root.
    assert clip_config(preset("robust"), clip) == preset("robust")
    assert clip_config(preset("robust"), _gt_clip([0.0, 60.0])).track_root
    # Several views of a root that stays put: held too.
    assert clip_config(preset("robust"), _gt_clip([0.0, 10.0], views=3)) == preset("robust")


def test_root_moves_on_rendered_clips(make_clip) -> None:
    # make_clip's arm (its root too) drifts 10 mm per frame in x.
    assert not root_moves(load_clip(make_clip(6, name="static").video))  # 50 mm at frame 5
    assert root_moves(load_clip(make_clip(7, name="moving").video))  # 60 mm at frame 6


# ---------------------------------------------------------------------------------------------
# The model's backgrounds


def test_a_background_of_the_wrong_size_is_one_line_naming_the_view(make_clip) -> None:
    clip = load_clip(make_clip(2).video)
    image = next(clip.frames(0, 1))[1]
    pose = clip.ground_truth_at(0)
    config = preset("robust")
    right = Background.of_image(image)
    wrong = Background.of_image(np.zeros((10, 12, 3), np.uint8))
    ArmModel.build(clip.camera, clip.skeleton, image, pose, config, backgrounds=[right])
    with pytest.raises(TrackingError) as info:
        ArmModel.build(
            [clip.camera] * 2, clip.skeleton, [image] * 2, pose, config,
            backgrounds=[right, wrong],
        )  # fmt: skip
    width, height = CLIP_SIZE
    assert str(info.value) == f"view 2: the background is 12x10, not the camera's {width}x{height}"
    with pytest.raises(TrackingError) as info:
        ArmModel.build(clip.camera, clip.skeleton, image, pose, config, backgrounds=[wrong])
    assert str(info.value) == f"the background is 12x10, not the camera's {width}x{height}"
    with pytest.raises(ValueError, match="2 cameras but 1 backgrounds"):
        ArmModel.build(
            [clip.camera] * 2, clip.skeleton, [image] * 2, pose, config, backgrounds=[right]
        )


def test_a_background_at_the_scoring_level_is_taken_as_it_is(make_clip) -> None:
    clip = load_clip(make_clip(2).video)
    image = next(clip.frames(0, 1))[1]
    pose = clip.ground_truth_at(0)
    config = preset("robust", max_image_side=32)  # 64x48 -> 32x24
    full = Background.of_image(image)
    a = ArmModel.build(clip.camera, clip.skeleton, image, pose, config, backgrounds=[full])
    b = ArmModel.build(
        clip.camera, clip.skeleton, image, pose, config, backgrounds=[full.scaled(0.5)]
    )
    assert a.appearance.scale == b.appearance.scale == 0.5
    assert a.appearance.binner.background.shape == (24, 32, 3)
    np.testing.assert_array_equal(a.appearance.binner.background, b.appearance.binner.background)
    assert a.appearance.refs.keys() == b.appearance.refs.keys()
    for joint, reference in a.appearance.refs.items():
        assert reference.tobytes() == b.appearance.refs[joint].tobytes()


# ---------------------------------------------------------------------------------------------
# End to end: a rendered two-view clip, each cue on and off

#: Measured on this clip (seed 1, 10 frames, 40 particles per joint, seed 3) at 133ca14,
#: the mean wrist error (mm) of each run: foreground 47.4, no foreground 23.2, halved
#: (320x240, foreground on) 29.1; the bounds are about 1.5 times that. (On this clip the
#: foreground cue costs accuracy: the shoulder's mean is 42.5 mm with it, 9.2 without.)
WRIST_BOUND_MM = {"foreground": 70.0, "no foreground": 35.0, "halved": 45.0}
#: The rendered clips' body stands still, so nothing is learnt from them (it would be in the
#: median); the foreground runs use the clean backdrop the renderer drew, given as an image.


@pytest.fixture(scope="module")
def two_views(tmp_path_factory):
    _, sidecar = synth.write_clip(
        tmp_path_factory.mktemp("two_views"), frames=10, seed=1, views=2, motion="mixed"
    )
    return load_clip(sidecar)


def _backdrop(clip, v: int):
    """View ``v``'s median over every frame of the clip, written as a PNG beside the clip: the
    backdrop where the arm passes, the still body included (as a given image would be)."""
    frames = [image for _, image in clip.sampled_frames(v, range(clip.frame_count))]
    path = clip.sidecar_path.parent / f"backdrop_{v}.png"
    cv2.imwrite(str(path), learn_background(frames, 25.0).image)
    return path


def _wrist_mm(result) -> float:
    return result.metrics.summary()["right_wrist"].mean_3d


def test_two_views_track_with_the_foreground_on_and_off(two_views) -> None:
    clip = two_views
    assert clip.camera.image_size == (640, 480) and len(clip.views) == 2
    # every row: this compares the cues, not the sampling (at 40 particles and 10 frames the
    # given backdrop, still body included, measured 102 mm with every third row)
    config = preset("robust", particles=40, seed=3, multi_view_row_step=1)
    assert config.foreground and config.max_image_side == 1024
    assert learn_backgrounds(clip, config) == (None, None)
    assert run(clip, config, stop=2).background_s == 0.0  # a still body: nothing learnt
    backdrop = tuple(_backdrop(clip, v) for v in range(len(clip.views)))
    given = dataclasses.replace(
        clip,
        views=tuple(
            dataclasses.replace(view, background_path=path)
            for view, path in zip(clip.views, backdrop, strict=True)
        ),
    )
    errors = {}
    for name, cfg, which in (
        ("foreground", config, given),
        ("no foreground", config.replace(foreground=False), given),
        # 640x480 scored at 320x240
        ("halved", config.replace(max_image_side=320, foreground=False), given),
    ):
        result = run(which, cfg)
        assert result.frames == clip.frame_count
        # The backgrounds' pass is timed, inside the total: given files are read then.
        if cfg.foreground:
            assert 0 < result.background_s < result.total_s
            line = format_table(result, which).splitlines()[-1]
            assert line.endswith(f"({result.background_s:.2f} s of it learning the backgrounds)")
            assert result.as_dict()["background_s"] == result.background_s
        else:
            assert result.background_s == 0.0
            assert "backgrounds" not in format_table(result, which)
        summary = result.metrics.summary()
        for joint in clip.skeleton.joints:
            assert np.isfinite(summary[joint].mean_3d) and np.isfinite(summary[joint].max_3d)
        errors[name] = _wrist_mm(result)
    for name, bound in WRIST_BOUND_MM.items():
        assert errors[name] < bound, errors
    # The backgrounds given: one per view at its scoring level.
    backgrounds = learn_backgrounds(given, config.replace(max_image_side=320))
    assert [b.image.shape for b in backgrounds] == [(240, 320, 3)] * 2
    assert all(b.known.mean() > 0.9 for b in backgrounds)
