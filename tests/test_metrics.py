"""The one renderer of the Table-1 metrics, checked letter for letter on hand-made errors."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from jcmm_viz.cli.track import format_table
from jcmm_viz.metrics import (
    FIGURES,
    MetricsCollector,
    figure_rows,
    format_joint_table,
    format_joint_table_markdown,
    format_value,
    markdown_table,
)

NAN = np.nan


@pytest.fixture
def summary():
    """Two scored frames of four joints, worked by hand:

    * root: never known, so not in the summary;
    * elbow: |e| (3, 4, 0) and (1, 0, 0): Mean (2, 2, 0), Std (1, 2, 0), 3D 5 and 1, px 2 and 4;
    * wrist: |e| (10, 40, 120) and (50, 40, 0): Mean (30, 40, 60), Std (20, 0, 60), 3D 126.9
      and 64.0 (mean 95.5), lost 1 of 2 (over 100 mm), px 10 (the NaN skipped);
    * hand: |e| (0, 0, 0) and (0, 0, 1), no pixel error at all (px NaN).
    """
    collector = MetricsCollector(
        ("root", "elbow", "wrist", "hand"),
        frames=[1, 2],
        errors=[
            np.array([[NAN] * 3, [3.0, -4.0, 0.0], [10.0, -40.0, 120.0], [0.0, 0.0, 0.0]]),
            np.array([[NAN] * 3, [1.0, 0.0, 0.0], [-50.0, 40.0, 0.0], [0.0, 0.0, 1.0]]),
        ],
        pixel_errors=[np.array([NAN, 2.0, NAN, NAN]), np.array([NAN, 4.0, 10.0, NAN])],
    )
    return collector.summary()


PLAIN = """\
joint                          X         Y         Z    3D mean   3D max      px   lost
elbow             Mean      2.00      2.00      0.00        3.0      5.0    3.00   0.0%
                   Std      1.00      2.00      0.00
wrist             Mean     30.00     40.00     60.00       95.5    126.9   10.00  50.0%
                   Std     20.00      0.00     60.00
hand              Mean      0.00      0.00      0.50        0.5      1.0     nan   0.0%
                   Std      0.00      0.00      0.50"""

MARKDOWN = """\
| joint |  | X | Y | Z | 3D mean | 3D max | px | lost | frames |
|---|---|---:|---:|---:|---:|---:|---:|---:|---:|
| elbow | Mean | 2.00 | 2.00 | 0.00 | 3.0 | 5.0 | 3.00 | 0.0% | 2 |
|  | Std | 1.00 | 2.00 | 0.00 |  |  |  |  |  |
| wrist | Mean | 30.00 | 40.00 | 60.00 | 95.5 | 126.9 | 10.00 | 50.0% | 2 |
|  | Std | 20.00 | 0.00 | 60.00 |  |  |  |  |  |
| hand | Mean | 0.00 | 0.00 | 0.50 | 0.5 | 1.0 | – | 0.0% | 2 |
|  | Std | 0.00 | 0.00 | 0.50 |  |  |  |  |  |"""


def test_plain_table(summary) -> None:
    assert format_joint_table(summary) == PLAIN


def test_markdown_table_has_the_same_rows(summary) -> None:
    assert format_joint_table_markdown(summary) == MARKDOWN


def test_empty_summary() -> None:
    assert format_joint_table({}) == PLAIN.splitlines()[0]
    assert format_joint_table_markdown({}).splitlines()[2] == (
        "| (no frame with ground truth after the start) |  |  |  |  |  |  |  |  |  |"
    )


def test_track_prints_the_plain_table(summary) -> None:
    result = SimpleNamespace(
        config=SimpleNamespace(algorithm="jcmm", preset="robust", particles=20, seed=3),
        frames=3,
        metrics=SimpleNamespace(summary=lambda: summary),
        ms_per_frame={"tracking": 1.234, "total": 2.5},
    )
    clip = SimpleNamespace(title="clip.avi")  # Clip.title: tests/test_recording_views.py
    assert format_table(result, clip) == (
        "clip.avi  algorithm=jcmm preset=robust N=20 seed=3 frames=3\n"
        + PLAIN
        + "\ntime per frame: 1.23 ms tracking (median), 2.50 ms total"
    )


def test_figure_rows_one_column_per_run(summary) -> None:
    rows = figure_rows([summary["wrist"], None, summary["hand"]])
    assert rows == [
        ["X", "Mean", "30.00", "–", "0.00"],
        ["", "Std", "20.00", "–", "0.00"],
        ["Y", "Mean", "40.00", "–", "0.00"],
        ["", "Std", "0.00", "–", "0.00"],
        ["Z", "Mean", "60.00", "–", "0.50"],
        ["", "Std", "60.00", "–", "0.50"],
        ["", "3D mean (mm)", "95.5", "–", "0.5"],
        ["", "3D max (mm)", "126.9", "–", "1.0"],
        ["", "reprojection (px)", "10.00", "–", "–"],
        ["", "lost (%)", "50.0", "–", "0.0"],
    ]
    marked = figure_rows([summary["elbow"]], cell=lambda f, i, m: f"{f.key}:{i}")
    assert [row[2] for row in marked] == [f"{f.key}:0" for f in FIGURES]


def test_format_value_and_markdown_table() -> None:
    assert format_value(1.005, 1) == "1.0" and format_value(2.0, 2) == "2.00"
    assert format_value(None, 2) == "–" and format_value(NAN, 2) == "–"
    assert format_value(float("inf"), 1, missing="n/a") == "n/a"
    assert format_value(NAN, 2, missing=None) == "nan"
    assert markdown_table(["a", "b"], [["1", "2"]]) == ["| a | b |", "|---|---|", "| 1 | 2 |"]
    assert markdown_table(["a", "b"], [], numbers_from=1)[1] == "|---|---:|"
