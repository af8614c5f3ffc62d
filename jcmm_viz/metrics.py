"""Accuracy metrics (Eqn 14/15 and more), collected from the event stream by an observer.

The paper's ``Mean`` (Eqn 14) is read as the mean *absolute* error per axis (a signed mean would
let errors of opposite sign cancel), and ``Std`` (Eqn 15) as the standard deviation of the
absolute error about that mean. Beside them: the mean and max 3D Euclidean error, the mean
reprojection error in pixels, and the fraction of frames lost (3D error over a threshold).
Frames without ground truth for a joint are skipped for that joint, and so is the start frame
(its pose is given, not tracked).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from jcmm_viz.events import FrameEvent

__all__ = ["MetricsCollector", "JointMetrics", "LOST_THRESHOLD_MM"]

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
