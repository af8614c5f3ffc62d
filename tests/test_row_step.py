"""Sampling a wide rectangle's rows (``row_step``, the wide rectangles' speed-up): both backends
give the same histograms, a rectangle over one colour sums to its full-row size within a
row's weight, every row is visited at step 1 (the plain histograms, bit for bit), the rows
visited are the image rows ``y % step == 0`` whatever the rectangle, and the step is only
taken by rectangles 15 px or higher: ``row_step`` with one view, ``multi_view_row_step``
with several.
"""

from __future__ import annotations

import numpy as np
import pytest

from jcmm_viz import synth
from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.filters import STEPPED_HEIGHT_PX, ArmModel
from jcmm_viz.likelihood import rect_histograms


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    video, _ = synth.write_clip(tmp_path_factory.mktemp("rows"), frames=2, seed=3, motion="frontal")
    return load_clip(video)


def _bins(height=80, width=100, seed=0):
    return np.random.default_rng(seed).integers(0, 6, (height, width))


RECTS = (
    np.array([[10.0, 40.0], [20.0, 12.5], [5.0, 5.0]]),
    np.array([[90.0, 40.0], [70.0, 66.0], [60.0, 70.0]]),
)


@pytest.mark.parametrize("step", [2, 3, 5])
def test_numba_and_numpy_sample_the_same_rows(step) -> None:
    bins = _bins()
    a, b = RECTS
    numba = rect_histograms(bins, 6, a, b, 20.0, backend="numba", row_step=step)
    numpy = rect_histograms(bins, 6, a, b, 20.0, backend="numpy", row_step=step)
    np.testing.assert_allclose(numba, numpy, rtol=1e-12, atol=1e-12)


def test_step_one_is_every_row_bit_for_bit() -> None:
    bins = _bins()
    a, b = RECTS
    plain = rect_histograms(bins, 6, a, b, 20.0)
    assert np.array_equal(rect_histograms(bins, 6, a, b, 20.0, row_step=1), plain)


def test_only_rows_divisible_by_the_step_count() -> None:
    bins = np.zeros((60, 60), np.int64)
    bins[1::3] = 1  # rows 1, 4, 7, ...: never visited at step 3
    bins[::3] = 2  # rows 0, 3, 6, ...: always
    hist = rect_histograms(bins, 3, np.array([[5.0, 30.0]]), np.array([[55.0, 30.0]]), 21.0,
                           row_step=3)  # fmt: skip
    assert hist[0, 1] == 0.0 and hist[0, 0] == 0.0 and hist[0, 2] > 0.0


def test_a_uniform_rectangle_keeps_its_size_within_a_row() -> None:
    bins = np.zeros((100, 200), np.int64)
    a, b = np.array([[20.0, 50.3]]), np.array([[180.0, 50.3]])
    full = rect_histograms(bins, 1, a, b, 20.0)[0, 0]
    for step in (2, 3):
        sampled = rect_histograms(bins, 1, a, b, 20.0, row_step=step)[0, 0]
        # the kernel's weight of one row is at most the rectangle's length (160 px)
        assert abs(sampled - full) < step * 160.0, (step, sampled, full)
        assert sampled == pytest.approx(full, rel=0.1)


@pytest.mark.parametrize("step", [0, -1])
def test_a_step_below_one_is_refused(step) -> None:
    with pytest.raises(ValueError, match="row_step must be >= 1"):
        rect_histograms(_bins(), 6, *RECTS, 20.0, row_step=step)


def test_only_rectangles_of_15_px_or_more_are_stepped_each_view_count_its_own(clip) -> None:
    image = next(clip.frames(0, 1))[1]
    pose = clip.ground_truth_at(0)
    robust = preset("robust")
    assert robust.multi_view_row_step == 3 and STEPPED_HEIGHT_PX == 15.0
    assert robust.row_step == 3 and robust.arm_height == 20.0
    one = ArmModel.build(clip.camera, clip.skeleton, image, pose, robust)
    assert one.appearance.row_step == 3  # one view's 20 px rectangles: its own row step
    mixed = robust.replace(row_step=2, multi_view_row_step=5)
    one = ArmModel.build(clip.camera, clip.skeleton, image, pose, mixed)
    assert one.appearance.row_step == 2
    narrow = ArmModel.build(clip.camera, clip.skeleton, image, pose, robust.replace(arm_height=10))
    assert narrow.appearance.row_step == 1  # 10 px: every row, as before
    two = ArmModel.build([clip.camera] * 2, clip.skeleton, [image] * 2, pose, mixed)
    assert [a.row_step for a in (two.appearance, two.other_views[0][1])] == [5, 5]
    two = ArmModel.build([clip.camera] * 2, clip.skeleton, [image] * 2, pose, robust)
    assert robust.multi_view_arm_height == 20.0
    assert [a.row_step for a in (two.appearance, two.other_views[0][1])] == [3, 3]
    narrow = robust.replace(multi_view_arm_height=14.0)
    two = ArmModel.build([clip.camera] * 2, clip.skeleton, [image] * 2, pose, narrow)
    assert two.appearance.row_step == 1
    paper = ArmModel.build([clip.camera] * 2, clip.skeleton, [image] * 2, pose, preset("paper"))
    assert paper.appearance.row_step == 1
