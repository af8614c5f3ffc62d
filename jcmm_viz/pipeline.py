"""The driver: every run of a tracker over a clip goes through here.

:func:`track` builds the model and the filter, decodes the frames (ahead, in a background
thread), steps the filter and joins the clip's ground truth to each event: the filter never
sees it. :func:`run` pulls those ``(event, image)`` pairs, hands each to the observers (the
metrics collector, a recorder, a progress bar, ...), and times the tracking apart from the
rest. Observers are callables ``observer(event, image)``; the tracker never sees them. A run
interrupted by an error or Ctrl-C still returns what it saw, marked so.
"""

from __future__ import annotations

import itertools
import math
import operator
import threading
import time
import weakref
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from jcmm_viz.camera import Camera
from jcmm_viz.clip import read_background
from jcmm_viz.config import TrackerConfig
from jcmm_viz.cues import (
    Background,
    downscale,
    learn_background,
    level_size,
    pyramid_scale,
    sample_indices,
    to_level,
)
from jcmm_viz.errors import TrackingError
from jcmm_viz.events import FrameEvent
from jcmm_viz.filters import JCMMPF, SPF, ArmModel, make_filter
from jcmm_viz.lost import LostDetector
from jcmm_viz.metrics import MetricsCollector

__all__ = ["RunResult", "run", "track", "Observer", "READ_AHEAD", "attach_ground_truth"]

Observer = Callable[[FrameEvent, np.ndarray], None]

#: Frames :func:`track` decodes ahead of the tracker, in a background thread.
READ_AHEAD = 4


def attach_ground_truth(
    event: FrameEvent, ground_truth: np.ndarray | None, camera: Camera
) -> FrameEvent:
    """``event`` with ``ground_truth`` ``(K, 3)`` (NaN where unknown, or None) and its pixels."""
    if ground_truth is None:
        return event
    gt_px = camera.project(np.nan_to_num(ground_truth, nan=0.0))[0]
    gt_px[~np.isfinite(ground_truth).all(axis=1)] = np.nan
    return event.with_ground_truth(ground_truth, gt_px)


#: A ground-truth root that moves farther than this (mm) from its frame-0 position moves.
ROOT_MOVES_MM = 50.0


def root_moves(clip) -> bool:
    """Whether the ground truth shows a root of ``clip`` moving more than
    :data:`ROOT_MOVES_MM` from where it is at frame 0."""
    gt = clip.ground_truth
    roots = list(clip.skeleton.roots)
    moved = np.linalg.norm(gt[:, roots] - gt[:1, roots], axis=-1)
    return bool(np.where(np.isfinite(moved), moved, 0.0).max(initial=0.0) > ROOT_MOVES_MM)


#: A body is seen moving when more than this share of frame 0's shoulder region is not the
#: clip's learnt background (the median over the views): measured over 16 clips, 30-74% per
#: view where the body moves (the median over a clip's views at least 43%), 3.5-19% where
#: it stays put and the median holds it (docs/tracker.md, "A body that moves").
SEEN_MOVING_SHARE = 0.3

#: What the images said of a clip whose ground truth could not (``root_motion`` ``auto``):
#: clip -> {the background pass's parameters: (moving, share)}. Set by
#: :func:`background_pass`, which decides while it learns the backgrounds it needs anyway.
_SEEN: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _seen_key(config: TrackerConfig) -> tuple:
    return (
        config.background_frames,
        config.background_share,
        config.foreground_threshold,
        config.max_image_side,
        config.root_flow_radius,
    )


def body_moves(config: TrackerConfig, clip, *, decide: bool = True) -> bool | None:
    """Whether ``clip``'s body is taken to move: ``config.root_motion`` when it says
    (``moving`` / ``still``); else (``auto``) :func:`root_moves`, or, when the ground truth
    cannot say (:func:`motion_unknown`), what the images show (:func:`seen_moving`; learnt
    once per clip and background settings). ``decide=False``: None rather than look."""
    if config.root_motion != "auto":
        return config.root_motion == "moving"
    if not motion_unknown(clip):
        return root_moves(clip)
    seen = seen_moving(clip, config, decide=decide)
    return None if seen is None else seen[0]


def seen_moving(clip, config: TrackerConfig, *, decide: bool = True) -> tuple[bool, float] | None:
    """``(moving, share)`` for a clip whose ground truth cannot say: ``share`` of frame 0's
    region around the root (``root_flow_radius``) is not the background learnt from the clip
    (the median over its views), and the body moves when it is over
    :data:`SEEN_MOVING_SHARE`. A body that stays put is in the median, so its region is the
    background; one that moves away leaves the backdrop there. None when not yet decided and
    not ``decide`` (else the background pass runs to decide)."""
    known = _SEEN.get(clip, {}).get(_seen_key(config))
    if known is None and decide:
        background_pass(clip, config)
        known = _SEEN[clip][_seen_key(config)]
    return known


def _region_share(
    clip, v: int, scale: float, frame0: np.ndarray, background: Background, config
) -> float:
    """The share of view ``v``'s frame-0 region around the first root that is foreground
    against ``background`` (both at the pyramid level ``scale``; the foreground cue's test,
    :meth:`~jcmm_viz.cues.Background.foreground_in`: unknown counts as foreground)."""
    camera = clip.views[v].camera
    point = clip.ground_truth[0, clip.skeleton.roots[0]]
    uv, in_front = camera.project(point)
    if not bool(in_front):
        return 0.0
    depth = float(camera.world_to_camera(point)[2])
    radius = scale * float(camera.K[0, 0]) * config.root_flow_radius / depth
    cx, cy = to_level(np.asarray(uv, np.float64), scale)
    height, width = background.known.shape
    # the disc's bounding box, inside the image: only its pixels are compared
    x0, x1 = max(0, math.floor(cx - radius)), min(width, math.ceil(cx + radius) + 1)
    y0, y1 = max(0, math.floor(cy - radius)), min(height, math.ceil(cy + radius) + 1)
    if x1 <= x0 or y1 <= y0:
        return 0.0
    ys, xs = np.ogrid[y0:y1, x0:x1]
    disc = (xs - cx) ** 2 + (ys - cy) ** 2 <= radius * radius
    if not disc.any():
        return 0.0
    foreground = background.foreground_in(frame0, (x0, y0, x1, y1), config.foreground_threshold)
    return float(foreground[disc].mean())


def motion_unknown(clip) -> bool:
    """Whether the ground truth cannot say the root moves: no root is known at any frame but
    the first (a clip whose ground truth only starts the tracker)."""
    roots = list(clip.skeleton.roots)
    return not np.isfinite(clip.ground_truth[1:, roots]).all(axis=-1).any()


def judged_by_images(config: TrackerConfig, clip) -> bool:
    """Whether the background pass decides if ``clip``'s body moves: ``root_motion`` is
    ``auto`` and the ground truth cannot say (:func:`motion_unknown`)."""
    return config.root_motion == "auto" and motion_unknown(clip)


def clip_config(config: TrackerConfig, clip, *, unseen: bool | None = None) -> TrackerConfig:
    """``config`` as it applies to ``clip`` (:meth:`TrackerConfig.for_clip`). ``unseen``: what
    to take a body the images have not yet judged for (moving or not) instead of running the
    background pass to look (for checks made before it); None looks."""
    if not config.track_moving_root:  # for_clip changes nothing: no need to look
        return config
    moves = body_moves(config, clip, decide=unseen is None)
    return config.for_clip(unseen if moves is None else moves, fps=clip.fps)


#: Why :func:`applied_changes` changed a configuration: the ground truth said, the images
#: did, or ``root_motion`` did.
ROOT_MOVES_REASON = f"the clip's ground-truth root moves more than {ROOT_MOVES_MM:g} mm"
ROOT_MOTION_REASON = "root_motion is 'moving'"


def seen_reason(moving: bool, share: float) -> str:
    """What the images showed (:func:`seen_moving`'s ``(moving, share)``), in words."""
    return (
        f"the images show the body {'moving' if moving else 'staying put'} ({100 * share:.0f}% "
        "of frame 0's shoulder region is not the clip's background)"
    )


def applied_changes(config: TrackerConfig, clip) -> dict:
    """What :func:`clip_config` changes in ``config`` for ``clip``, field -> applied value,
    with ``reason``; empty when it changes nothing."""
    if not config.track_moving_root:  # for_clip changes nothing
        return {}
    changes = config.changes_for_clip(body_moves(config, clip), fps=clip.fps)
    if not changes:
        return {}
    if config.root_motion != "auto":
        reason = ROOT_MOTION_REASON
    elif motion_unknown(clip):
        reason = seen_reason(*seen_moving(clip, config))
    else:
        reason = ROOT_MOVES_REASON
    return {"reason": reason, **changes}


def learn_backgrounds(clip, config: TrackerConfig) -> tuple[Background | None, ...]:
    """Each view's background at its scoring level (jcmm_viz.cues): the view's own
    background file when the clip gives one (``View.background_path``: an image, known
    everywhere, or the median of ``config.background_frames`` frames of a video), else,
    when the clip's ground-truth root moves, the median of ``config.background_frames``
    frames spread over the whole clip, known where ``config.background_share`` of them agree
    with it; else None (no foreground cue for that view: a body
    that stays put is in the median, and measured on the rendered clips the cue then costs
    accuracy). The views are read in parallel threads (OpenCV releases the GIL while it
    decodes)."""
    return background_pass(clip, config)[0]


#: The most bytes of scoring-level frames :func:`background_pass` keeps for the tracker by
#: default (``keep_bytes``; ``--frame-memory`` on the command line); the frames past them are
#: decoded again. A 1080x1920 view scored at 540x960 is 1.5 MB a frame: 1 GiB keeps 172
#: frames of the real footage's four views.
KEEP_BYTES = 1 << 30


@dataclass(frozen=True)
class KeptFrames:
    """Clip frames ``start .. stop - 1`` at each view's scoring level, as the background pass
    decoded them: ``images[i]`` holds frame ``start + i``'s BGR images, one per view in view
    order. Tracking them decodes no view twice (:func:`track`'s ``kept``)."""

    start: int
    images: tuple[tuple[np.ndarray, ...], ...]

    @property
    def stop(self) -> int:
        return self.start + len(self.images)

    def __iter__(self) -> Iterator[tuple[int, tuple[np.ndarray, ...]]]:
        return iter(enumerate(self.images, self.start))


def view_levels(clip, config: TrackerConfig) -> list[float]:
    """Each view's scoring level (``config.max_image_side``'s pyramid scale), in view order."""
    return [pyramid_scale(view.camera.image_size, config.max_image_side) for view in clip.views]


def background_pass(
    clip,
    config: TrackerConfig,
    *,
    keep: tuple[int, int] | None = None,
    keep_bytes: int | None = None,
) -> tuple[tuple[Background | None, ...], KeptFrames | None]:
    """``(backgrounds, kept)``: :func:`learn_backgrounds`, and, with ``keep = (start,
    stop)``, the frames of that range at their scoring level as the pass decoded them, from
    ``start`` on and within ``keep_bytes`` (None: :data:`KEEP_BYTES`; 0 keeps none), None
    when nothing is kept. Frames are kept
    only when every view's background is learnt from the clip (only then are every view's
    frames decoded here). The backgrounds are the same with or without ``keep``."""
    indices = sample_indices(clip.frame_count, config.background_frames)
    moving = body_moves(config, clip, decide=False)
    deciding = moving is None  # the images decide: learnt as for a moving body, then judged
    if deciding:
        moving = True
    views = clip.views
    scales = view_levels(clip, config)
    keep_bytes = KEEP_BYTES if keep_bytes is None else operator.index(keep_bytes)
    if keep_bytes < 0:
        raise ValueError(f"keep_bytes must be >= 0, got {keep_bytes}")
    kept_range = range(0)
    if keep is not None and moving and all(view.background_path is None for view in views):
        first, stop = keep
        sizes = [level_size(v.camera.image_size, s) for v, s in zip(views, scales, strict=True)]
        frame_bytes = sum(3 * width * height for width, height in sizes)
        kept_range = range(first, first + min(max(0, stop - first), keep_bytes // frame_bytes))

    def one(v: int) -> tuple[Background | None, list[np.ndarray]]:
        view, scale = views[v], scales[v]
        given = view.background_path
        if given is not None:
            image = read_background(given, view.camera.image_size, config.background_frames)
            background = Background.of_image(image).scaled(scale)
            if deciding:
                ((_, frame0),) = clip.sampled_frames(v, [0])
                shares[v] = _region_share(
                    clip, v, scale, downscale(frame0, scale), background, config
                )
            return background, []
        if not moving:
            return None, []
        sampled = set(indices)
        samples, kept = [], []
        frames = clip.sampled_frames(v, sorted(sampled.union(kept_range)))
        for index, image in frames:
            if abandoned.is_set():  # the caller was interrupted: nobody waits for the rest
                frames.close()
                return None, []
            level = downscale(image, scale)
            if index in sampled:
                samples.append(level)
            if index in kept_range:
                kept.append(level)
        threshold, share = config.foreground_threshold, config.background_share
        background = learn_background(samples, threshold, share)
        if deciding:  # frame 0 is always sampled, and first
            shares[v] = _region_share(clip, v, scale, samples[0], background, config)
        return background, kept

    # A Ctrl-C reaches the main thread while it waits here; the pool's exit would then wait
    # for every view's whole pass (seconds of 1080p decoding), so the workers are told first.
    abandoned = threading.Event()
    shares = [0.0] * len(views)
    pool = ThreadPoolExecutor(len(views), thread_name_prefix="jcmm-viz-bg")
    try:
        results = list(pool.map(one, range(len(views))))
    except BaseException:
        abandoned.set()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    backgrounds = tuple(background for background, _ in results)
    if deciding:
        share = float(np.median(shares))
        seen = share > SEEN_MOVING_SHARE
        _SEEN.setdefault(clip, {})[_seen_key(config)] = (seen, share)
        if not seen:  # a body that stays put is in the median: no background to learn
            given = tuple(
                b if v.background_path else None for b, v in zip(backgrounds, views, strict=True)
            )
            return given, None
    if not kept_range:
        return backgrounds, None
    images = tuple(zip(*(kept for _, kept in results), strict=True))
    return backgrounds, KeptFrames(kept_range.start, images)


def timed_backgrounds(clip, config: TrackerConfig) -> tuple[tuple | None, float]:
    """``(backgrounds, seconds)``: what the foreground cue of ``config`` uses on ``clip``
    (:func:`learn_backgrounds`; None with the cue off) and the seconds it took to learn them
    (0 when no view has one: nothing was read)."""
    backgrounds, _, seconds = timed_background_pass(clip, config)
    return backgrounds, seconds


def timed_background_pass(
    clip,
    config: TrackerConfig,
    *,
    keep: tuple[int, int] | None = None,
    keep_bytes: int | None = None,
) -> tuple[tuple | None, KeptFrames | None, float]:
    """``(backgrounds, kept, seconds)``: :func:`timed_backgrounds` with the frames
    :func:`background_pass` kept of ``keep`` within ``keep_bytes`` (None with the cue off)."""
    if not config.foreground:  # which no clip changes (for_clip)
        return None, None, 0.0
    t0 = time.perf_counter()
    backgrounds, kept = background_pass(clip, config, keep=keep, keep_bytes=keep_bytes)
    learnt = judged_by_images(config, clip) or any(b is not None for b in backgrounds)
    return backgrounds, kept, time.perf_counter() - t0 if learnt else 0.0


def track(
    clip,
    config: TrackerConfig,
    *,
    start: int = 0,
    stop: int | None = None,
    read_ahead: int = READ_AHEAD,
    backgrounds: tuple[Background | None, ...] | None = None,
    make: Callable[[ArmModel, TrackerConfig], JCMMPF | SPF] = make_filter,
    level_frames: bool = False,
    kept: KeptFrames | None = None,
) -> Iterator[tuple[FrameEvent, np.ndarray]]:
    """Track ``clip`` (a :class:`jcmm_viz.clip.Clip`) over frames ``[start, stop)``.

    Yields ``(event, image)`` per frame, the image being the decoded BGR frame (for a
    multi-view clip, a tuple of one frame per view, in view order) and the event carrying the
    clip's ground truth of that frame (its pixels in the first view). The appearance and bone lengths come from
    frame 0; the track starts from the ground truth at ``start``. The video is decoded
    ``read_ahead`` frames ahead in a background thread (0: in line); the results are the same
    either way. ``backgrounds``: the views' backgrounds for the foreground cue as
    :func:`learn_backgrounds` gives them (a caller that also shows them learns them once);
    None learns them here when the cue is on. ``make`` builds the filter from the model and
    the configuration (:func:`~jcmm_viz.filters.make_filter`; a study that changes a filter's
    stages passes its own, e.g. ``benchmarks/real_footage.py --given``).

    ``level_frames``: yield each view's frame at its scoring level (what the tracker scores)
    instead of full size, for callers that do not show the video. ``kept`` (with
    ``level_frames``): the frames :func:`background_pass` kept from ``start`` on, tracked
    without decoding them again; the frames after them are decoded. The events are the same
    bit for bit either way.
    """
    stop = clip.frame_count if stop is None else stop
    if kept is not None and not level_frames:
        raise ValueError("kept frames are at the scoring level: track them with level_frames")
    if kept is not None and not (kept.start == start and kept.stop <= stop):
        raise ValueError(f"frames {kept.start}:{kept.stop} kept, not from {start} within {stop}")
    views = clip.views
    multi = len(views) > 1
    # At the scoring level, each view's frames are averaged down where they are decoded (in
    # the read-ahead threads, the views in parallel), not here.
    at = {}
    if level_frames:
        levels = view_levels(clip, config)
        at = {"levels": levels} if multi else {"level": levels[0]}
    decode = clip.view_frames if multi else clip.frames
    decoded = decode(start if kept is None else kept.stop, stop, read_ahead=read_ahead, **at)
    try:
        frames: Iterator = decoded
        if kept is not None:
            frames = itertools.chain(
                ((i, images if multi else images[0]) for i, images in kept), frames
            )
        reference = clip.ground_truth_at(0)
        if start == 0:
            first = next(frames, None)
            if first is None:
                return
            ref_image = first[1]
            pending = [first]
        else:
            ref_image = next(decode(0, 1))[1]
            pending = []
        start_pose = clip.ground_truth_at(start)
        if start_pose is None or not np.isfinite(start_pose).all():
            raise TrackingError(
                f"frame {start} has no complete ground truth to start the track from"
            )
        cameras = tuple(view.camera for view in views) if multi else clip.camera
        if backgrounds is None:
            backgrounds, _ = timed_backgrounds(clip, config)
        # After the pass: where the images judge whether the body moves, it is the pass that
        # looked (clip_config would otherwise run one of its own, decoding every view twice).
        config = clip_config(config, clip)
        if backgrounds is not None and all(b is None for b in backgrounds):
            backgrounds = None
        try:
            model = ArmModel.build(
                cameras, clip.skeleton, ref_image, reference, config, start_pose, backgrounds,
                view_names=tuple(view.name for view in views),
            )  # fmt: skip
        except TrackingError as exc:  # the clip's frame 0 cannot be learnt: name the clip
            raise TrackingError(f"{clip.sidecar_path}: {exc}") from None
        tracker = make(model, config)
        for index, image in itertools.chain(pending, frames):
            event = tracker.step(index, image, time=index / clip.fps)
            yield attach_ground_truth(event, clip.ground_truth_at(index), clip.camera), image
    finally:
        decoded.close()


@dataclass
class RunResult:
    """What a run produced: the metrics collector, the lost-frame detector (it never reads
    the ground truth; see :mod:`jcmm_viz.lost`) and the timings (ms per frame)."""

    config: TrackerConfig
    metrics: MetricsCollector
    frames: int = 0
    tracking_ms: list[float] = field(default_factory=list)
    total_s: float = 0.0
    interrupted: BaseException | None = None
    lost: LostDetector | None = None
    #: Seconds spent learning the views' backgrounds before frame 0 (in ``total_s`` too).
    background_s: float = 0.0

    @property
    def ms_per_frame(self) -> dict[str, float]:
        if not self.frames:
            return {"total": float("nan"), "tracking": float("nan")}
        return {
            "total": 1000.0 * self.total_s / self.frames,
            "tracking": float(np.median(self.tracking_ms)),
        }

    def as_dict(self, clip_name: str | None = None) -> dict:
        """The ``--metrics`` JSON document.

        ``per_joint`` holds each joint's accuracy (joints with ground truth after the start)
        and, for every joint, the detector's ``lost_frames``, ``first_lost`` (None when never
        lost), ``lost_reasons`` and ``median_ess``; ``lost_detector`` its thresholds.
        """
        cfg = self.config
        per_joint = {k: v.as_dict() for k, v in self.metrics.summary().items()}
        if self.lost is not None:
            for name, lost in self.lost.summary().items():
                per_joint[name] = {**per_joint.get(name, {}), **lost.as_dict()}
        out = {
            "algorithm": cfg.algorithm,
            "preset": cfg.preset,
            "particles_per_joint": cfg.particles,
            "frames": self.frames,
            "seed": cfg.seed,
            "per_joint": per_joint,
            "ms_per_frame": self.ms_per_frame,
            "background_s": self.background_s,
            "config": cfg.as_dict(),
        }
        if self.lost is not None:
            out["lost_detector"] = self.lost.thresholds()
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
    lost: LostDetector | None = None,
    backgrounds: tuple[Background | None, ...] | None = None,
    background_s: float = 0.0,
    make: Callable[[ArmModel, TrackerConfig], JCMMPF | SPF] = make_filter,
    level_frames: bool = False,
    kept: KeptFrames | None = None,
    keep_bytes: int | None = None,
) -> RunResult:
    """Track ``clip`` over ``[start, stop)``, feeding every observer.

    Every event goes to the metrics collector and a :class:`~jcmm_viz.lost.LostDetector`
    (``lost``, to share one with the observers, else a new one) before the observers.

    ``tracking_ms`` times the tracker's step and the frame decode; the observers' time is
    only in ``total_s``. Exceptions listed in ``catch`` (e.g. ``KeyboardInterrupt``) end the
    run early and are stored in ``interrupted``; others propagate after the observers saw
    every completed frame. ``read_ahead`` frames are decoded ahead in a background thread;
    ``backgrounds`` and ``make`` go to :func:`track`; without ``backgrounds`` the foreground
    cue's are learnt here first (:func:`timed_backgrounds`), timed in ``background_s``.
    ``background_s``: the seconds a caller spent learning the ``backgrounds`` it hands in (to
    show them too), counted in ``total_s`` and ``background_s`` alike. ``level_frames``
    (:func:`track`'s): the observers are handed each frame at its scoring level, and the
    frames the background pass decoded are tracked without decoding them again (each view of
    the real footage is then decoded once, not twice). ``kept``: the frames a caller's own
    :func:`timed_background_pass` kept, with the ``backgrounds`` it learnt. ``keep_bytes``:
    the most the background pass learnt here may keep (:func:`background_pass`; 0 decodes
    every frame again, using the least memory); the events are the same bits either way.
    """
    observers = list(observers)
    result = RunResult(config, MetricsCollector(clip.skeleton.joints))
    result.lost = LostDetector(config) if lost is None else lost
    t0 = time.perf_counter() - background_s
    stream = None
    try:
        if backgrounds is None:
            keep = (start, clip.frame_count if stop is None else stop) if level_frames else None
            backgrounds, kept, background_s = timed_background_pass(
                clip, config, keep=keep, keep_bytes=keep_bytes
            )
        result.background_s = background_s
        stream = track(
            clip, config, start=start, stop=stop, read_ahead=read_ahead,
            backgrounds=backgrounds, make=make, level_frames=level_frames, kept=kept,
        )  # fmt: skip
        while True:
            tick = time.perf_counter()
            item = next(stream, None)
            if item is None:
                break
            result.tracking_ms.append(1000.0 * (time.perf_counter() - tick))
            event, image = item
            result.metrics(event)
            result.lost(event)
            for observer in observers:
                observer(event, image)
            # Counted once every observer has it: a frame stopped part-way (Ctrl-C before the
            # recorder saw it) is not in the count.
            result.frames += 1
    except catch as exc:
        result.interrupted = exc
    finally:
        if stream is not None:
            stream.close()  # stops and joins the decoding thread now, not at collection
        result.total_s = time.perf_counter() - t0
    return result
