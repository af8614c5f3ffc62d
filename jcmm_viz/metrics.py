"""Accuracy metrics (Eqn 14/15 and more), collected from the event stream by an observer.

The paper's ``Mean`` (Eqn 14) is read as the mean *absolute* error per axis (a signed mean would
let errors of opposite sign cancel), and ``Std`` (Eqn 15) as the standard deviation of the
absolute error about that mean. Beside them: the mean and max 3D Euclidean error, the mean
reprojection error in pixels, and the fraction of frames lost (3D error over a threshold).
Frames without ground truth for a joint are skipped for that joint, and so is the start frame
(its pose is given, not tracked).

The figures are also *rendered* here, once: :data:`FIGURES` says which figures a table shows,
in what order, under which label and with how many digits; :func:`format_joint_table` (plain
text, ``jcmm-viz track``) and :func:`format_joint_table_markdown` (the recording's summary)
print one Mean and one Std row per joint; :func:`figure_rows` gives the rows of a table with
one column per run (``bench``'s Tables 1 and 3).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from jcmm_viz.events import FrameEvent

__all__ = [
    "MetricsCollector",
    "JointMetrics",
    "LOST_THRESHOLD_MM",
    "AXES",
    "Figure",
    "FIGURES",
    "format_value",
    "background_share_of_total",
    "format_time_per_frame",
    "format_joint_table",
    "format_joint_table_markdown",
    "figure_rows",
    "markdown_table",
]

LOST_THRESHOLD_MM = 100.0


@dataclass(frozen=True)
class JointMetrics:
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    mean_3d: float
    max_3d: float
    mean_px: float
    lost_fraction: float
    frames: int

    def as_dict(self) -> dict:
        return {
            "mean": list(self.mean),
            "std": list(self.std),
            "mean_3d": self.mean_3d,
            "max_3d": self.max_3d,
            "mean_px": self.mean_px,
            "lost_fraction": self.lost_fraction,
            "frames": self.frames,
        }


@dataclass
class MetricsCollector:
    """An observer: call it with each :class:`FrameEvent`; it keeps the per-frame errors.

    Only a few floats per joint and frame are kept, whatever N is.
    """

    joints: tuple[str, ...]
    lost_threshold: float = LOST_THRESHOLD_MM
    skip_first: bool = True
    frames: list[int] = field(default_factory=list)
    errors: list[np.ndarray] = field(default_factory=list)  # (K, 3) signed, NaN unknown
    pixel_errors: list[np.ndarray] = field(default_factory=list)  # (K,)
    _seen: int = 0

    def __call__(self, event: FrameEvent) -> None:
        self._seen += 1
        if self.skip_first and self._seen == 1:
            return
        if event.ground_truth is None:
            return
        self.frames.append(event.frame)
        self.errors.append(event.estimate - event.ground_truth)
        self.pixel_errors.append(np.linalg.norm(event.estimate_px - event.ground_truth_px, axis=1))

    def per_frame_3d(self) -> np.ndarray:
        """``(F, K)`` 3D errors in mm (NaN where unknown)."""
        if not self.errors:
            return np.zeros((0, len(self.joints)))
        return np.linalg.norm(np.array(self.errors), axis=2)

    def summary(self) -> dict[str, JointMetrics]:
        errors = np.array(self.errors).reshape(-1, len(self.joints), 3)
        pixels = np.array(self.pixel_errors).reshape(-1, len(self.joints))
        out = {}
        for k, name in enumerate(self.joints):
            e = errors[:, k]
            known = np.isfinite(e).all(axis=1)
            if not known.any():
                continue
            e = np.abs(e[known])
            d3 = np.linalg.norm(e, axis=1)
            px = pixels[known, k]
            px = px[np.isfinite(px)]
            mean = e.mean(axis=0)
            std = np.sqrt(((e - mean) ** 2).mean(axis=0))
            out[name] = JointMetrics(
                mean=tuple(float(v) for v in mean),
                std=tuple(float(v) for v in std),
                mean_3d=float(d3.mean()),
                max_3d=float(d3.max()),
                mean_px=float(px.mean()) if px.size else float("nan"),
                lost_fraction=float((d3 > self.lost_threshold).mean()),
                frames=int(known.sum()),
            )
        return out


# --------------------------------------------------------------------------------------------
# Rendering

AXES = ("X", "Y", "Z")


def background_share_of_total(seconds: float | None) -> str:
    """``"1.35 s of it learning the backgrounds"`` for a run whose total time per frame holds
    a background pass of ``seconds`` (:attr:`jcmm_viz.pipeline.RunResult.background_s`);
    ``""`` when it holds none."""
    return f"{seconds:.2f} s of it learning the backgrounds" if seconds and seconds > 0 else ""


def format_time_per_frame(tracking_ms: float, total_ms: float, background_s: float | None) -> str:
    """The ``time per frame`` line of ``track``, ``record`` and ``inspect``: the median
    tracking time, the total, and what the total holds of learning the backgrounds."""
    if not (math.isfinite(tracking_ms) and math.isfinite(total_ms)):
        return "time per frame: no frame after the start, nothing to time"
    share = background_share_of_total(background_s)
    return f"time per frame: {tracking_ms:.2f} ms tracking (median), {total_ms:.2f} ms total" + (
        f" ({share})" if share else ""
    )


def format_value(value: float | None, digits: int, missing: str | None = "–") -> str:
    """``value`` with ``digits`` decimals; ``missing`` for None or a non-finite value
    (``missing=None``: Python's own ``nan``/``inf``)."""
    if value is None:
        return "–" if missing is None else missing
    if missing is not None and not math.isfinite(value):
        return missing
    return f"{value:.{digits}f}"


@dataclass(frozen=True)
class Figure:
    """One figure of a joint's :class:`JointMetrics` as the tables show it."""

    key: str  # "mean" or "std" (per axis), else the JointMetrics attribute
    axis: int | None  # 0, 1, 2 for the per-axis Mean and Std
    label: str  # its row in a table with one column per run
    heading: str  # its column in a table with one row per joint
    digits: int
    scale: float = 1.0
    suffix: str = ""  # after the value where the heading does not give the unit

    def value(self, m: JointMetrics) -> float:
        v = getattr(m, self.key)
        return (v if self.axis is None else v[self.axis]) * self.scale

    def text(self, m: JointMetrics | None, missing: str | None = "–") -> str:
        return format_value(None if m is None else self.value(m), self.digits, missing)


#: Every figure in the paper's Table 1 order: Mean and Std (Eqn 14/15) per axis, then the
#: figures that tell a good track from a lost one.
FIGURES: tuple[Figure, ...] = tuple(
    Figure(key, a, label, axis, 2)
    for a, axis in enumerate(AXES)
    for key, label in (("mean", "Mean"), ("std", "Std"))
) + (
    Figure("mean_3d", None, "3D mean (mm)", "3D mean", 1),
    Figure("max_3d", None, "3D max (mm)", "3D max", 1),
    Figure("mean_px", None, "reprojection (px)", "px", 2),
    Figure("lost_fraction", None, "lost (%)", "lost", 1, scale=100.0, suffix="%"),
)

_MEAN = tuple(f for f in FIGURES if f.key == "mean")
_STD = tuple(f for f in FIGURES if f.key == "std")
_WHOLE = tuple(f for f in FIGURES if f.axis is None)
# Plain-text column widths (joint, statistic, the figures) and the gap before each column.
_WIDTHS = (16, 5) + (9,) * len(_MEAN) + (8, 8, 7, 6)
_GAPS = ("",) + (" ",) * (1 + len(_MEAN)) + ("   ",) + (" ",) * (len(_WHOLE) - 1)


def _joint_rows(
    summary: Mapping[str, JointMetrics], missing: str | None, frames: bool
) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the per-joint table: a Mean row with the whole-joint figures, then
    a Std row, for each joint."""
    header = ["joint", ""] + [f.heading for f in _MEAN + _WHOLE] + (["frames"] if frames else [])
    rows = []
    for joint, m in summary.items():
        whole = [f.text(m, missing) + f.suffix for f in _WHOLE]
        rows.append(
            [joint, "Mean"]
            + [f.text(m, missing) for f in _MEAN]
            + whole
            + ([str(m.frames)] if frames else [])
        )
        rows.append(
            ["", "Std"] + [f.text(m, missing) for f in _STD] + [""] * (len(whole) + int(frames))
        )
    return header, rows


def format_joint_table(summary: Mapping[str, JointMetrics]) -> str:
    """The per-joint table as aligned plain text (``jcmm-viz track``): per joint a Mean row
    (per axis, then 3D mean, 3D max, px, lost) and a Std row, in mm."""
    # missing=None: a NaN prints as "nan", as this table always has.
    header, rows = _joint_rows(summary, missing=None, frames=False)
    lines = []
    for row in [header] + rows:
        cells = [
            cell.ljust(width) if i == 0 else cell.rjust(width)
            for i, (cell, width) in enumerate(zip(row, _WIDTHS, strict=True))
        ]
        lines.append("".join(gap + cell for gap, cell in zip(_GAPS, cells, strict=True)).rstrip())
    return "\n".join(lines)


def format_joint_table_markdown(summary: Mapping[str, JointMetrics]) -> str:
    """:func:`format_joint_table`'s rows as a markdown table, with each joint's scored frames."""
    header, rows = _joint_rows(summary, missing="–", frames=True)
    if not rows:
        rows = [["(no frame with ground truth after the start)"] + [""] * (len(header) - 1)]
    return "\n".join(markdown_table(header, rows, numbers_from=2))


def figure_rows(
    columns: Sequence[JointMetrics | None],
    cell: Callable[[Figure, int, JointMetrics | None], str] | None = None,
) -> list[list[str]]:
    """The rows of a table with one column per run (None: no figures), one per
    :data:`FIGURES` entry: ``[axis, label, cell, ...]``, the axis on its Mean row only.

    ``cell(figure, column, metrics)`` writes a cell; by default :meth:`Figure.text`.
    """
    if cell is None:

        def cell(figure: Figure, column: int, m: JointMetrics | None) -> str:
            return figure.text(m)

    return [
        [AXES[f.axis] if f.key == "mean" else "", f.label]
        + [cell(f, i, m) for i, m in enumerate(columns)]
        for f in FIGURES
    ]


def markdown_table(
    header: Sequence[str], rows: Sequence[Sequence[str]], numbers_from: int | None = None
) -> list[str]:
    """The lines of a markdown table; columns from ``numbers_from`` on are right-aligned."""
    align = [
        "---:" if numbers_from is not None and i >= numbers_from else "---"
        for i in range(len(header))
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines
