"""Running a tracker over a clip with observers: the glue the CLI and benchmarks share.

``run`` pulls ``(event, image)`` pairs from :func:`jcmm_viz.filters.track`, hands each to the
observers (the metrics collector, a recorder, a progress bar, ...), and times the tracking
apart from the rest. Observers are callables ``observer(event, image)``; the tracker never
sees them. A run interrupted by an error or Ctrl-C still returns what it saw, marked so.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from jcmm_viz.config import TrackerConfig
from jcmm_viz.events import FrameEvent
from jcmm_viz.filters import READ_AHEAD, track
from jcmm_viz.metrics import MetricsCollector

__all__ = ["RunResult", "run", "Observer"]

Observer = Callable[[FrameEvent, np.ndarray], None]


@dataclass
class RunResult:
    """What a run produced: the metrics collector and the timings (ms per frame)."""

    config: TrackerConfig
    metrics: MetricsCollector
    frames: int = 0
    tracking_ms: list[float] = field(default_factory=list)
    total_s: float = 0.0
    interrupted: BaseException | None = None

    @property
    def ms_per_frame(self) -> dict[str, float]:
        if not self.frames:
            return {"total": float("nan"), "tracking": float("nan")}
        return {
            "total": 1000.0 * self.total_s / self.frames,
            "tracking": float(np.median(self.tracking_ms)),
        }

    def as_dict(self, clip_name: str | None = None) -> dict:
        """The ``--metrics`` JSON document."""
        cfg = self.config
        out = {
            "algorithm": cfg.algorithm,
            "preset": cfg.preset,
            "particles_per_joint": cfg.particles,
            "frames": self.frames,
            "seed": cfg.seed,
            "per_joint": {k: v.as_dict() for k, v in self.metrics.summary().items()},
            "ms_per_frame": self.ms_per_frame,
            "config": cfg.as_dict(),
        }
        if clip_name is not None:
            out["clip"] = clip_name
        if self.interrupted is not None:
            out["interrupted"] = type(self.interrupted).__name__
        return out


def run(
    clip,
    config: TrackerConfig,
    *,
    start: int = 0,
    stop: int | None = None,
    observers: Iterable[Observer] = (),
    catch: tuple[type[BaseException], ...] = (),
    read_ahead: int = READ_AHEAD,
) -> RunResult:
    """Track ``clip`` over ``[start, stop)``, feeding every observer.

    ``tracking_ms`` times the tracker's step and the frame decode; the observers' time is
    only in ``total_s``. Exceptions listed in ``catch`` (e.g. ``KeyboardInterrupt``) end the
    run early and are stored in ``interrupted``; others propagate after the observers saw
    every completed frame. ``read_ahead`` frames are decoded ahead in a background thread
    (see :func:`jcmm_viz.filters.track`).
    """
    observers = list(observers)
    result = RunResult(config, MetricsCollector(clip.skeleton.joints))
    t0 = time.perf_counter()
    stream = track(clip, config, start=start, stop=stop, read_ahead=read_ahead)
    try:
        while True:
            tick = time.perf_counter()
            item = next(stream, None)
            if item is None:
                break
            result.tracking_ms.append(1000.0 * (time.perf_counter() - tick))
            event, image = item
            result.metrics(event)
            for observer in observers:
                observer(event, image)
            # Counted once every observer has it: a frame stopped part-way (Ctrl-C before the
            # recorder saw it) is not in the count.
            result.frames += 1
    except catch as exc:
        result.interrupted = exc
    finally:
        result.total_s = time.perf_counter() - t0
    return result
