"""The likelihood seam: how the weigh stage of a filter scores 3D particles against a frame.

A filter only ever calls a :class:`Likelihood`: ``observe(image)`` once per frame, then
``score(observation, joint, points, parent)`` for 3D particles of a joint with the 3D position
(or positions) of its parent, and gets back :class:`JointScores` (log-likelihoods, which
particles could be scored, and what to draw of them). :class:`RectangleLikelihood` is the
paper's section 3.2 on one calibrated camera: the colour histogram of the rectangle between a
joint's projection and its parent's (a patch for a root), scored at the view's pyramid level,
with the parts a view may add: the foreground bin (in the colours, jcmm_viz.cues), a tracked
root's context (the rectangle above it, :data:`ROOT_CONTEXT_MM`) and the edges along a limb's
borders. Each part's share of every particle's score is in ``JointScores.components``. A sum
over several camera views is :class:`MultiViewLikelihood`; the filters do not change.

What else may read a frame as the likelihood sees it (a tracked root's image motion,
jcmm_viz.flow) asks :meth:`Likelihood.frames` for each view's :class:`ViewFrame`: its camera,
the frame at its scoring level and its foreground test, with no second downscale.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numpy as np

from jcmm_viz.camera import Camera
from jcmm_viz.cues import (
    EDGE_ORIENTATIONS,
    EDGE_STRIP_PX,
    LazyEdgeBins,
    at_level,
    edge_alignment,
    to_level,
)
from jcmm_viz.likelihood import AppearanceModel, rect_axes, rect_corners, rect_histograms

#: The rectangle above a root whose look at frame 0 it keeps (mm along the scene's up): a
#: shoulder has background and the side of the head above it, never the chest.
ROOT_CONTEXT_MM = (40.0, 160.0)

__all__ = [
    "JointScores",
    "Likelihood",
    "ViewFrame",
    "RectangleLikelihood",
    "MultiViewLikelihood",
]


@dataclass(frozen=True, eq=False)
class JointScores:
    """What scoring M particles of one joint gave.

    Attributes:
        log_likelihoods: (M,) ``log P(z | x)``; ``-inf`` where the particle could not be scored.
        visible: (M,) bool, the particle (and its parent end) seen by the camera.
        projected: (M, 2) the particles' pixels (NaN behind the camera), for display.
        parent_px: (2,) or (M, 2) the parent end's pixels (NaN behind the camera); None for a
            root, whose patch is centred on its own pixel.
        components: name -> (M,) float64, the parts ``log_likelihoods`` is the sum of, for
            explaining a score (observation only: nothing is weighed by them). Where a particle
            is scored (finite) they sum to its log-likelihood up to float rounding; where it
            is not they are 0. Names: a cue's (``colour``, ``foreground``, ``end_cap``), a
            view's cues prefixed by the view (``C1/colour``), ``lookahead``; may be empty.
    """

    log_likelihoods: np.ndarray
    visible: np.ndarray
    projected: np.ndarray
    parent_px: np.ndarray | None
    components: Mapping[str, np.ndarray] = field(default_factory=dict)


class Likelihood(Protocol):
    """What the filters' weigh stage needs from an observation model."""

    def observe(self, image: np.ndarray) -> Any:
        """Per-frame preparation of ``image`` (BGR), passed back to :meth:`score`."""

    def score(
        self, observation: Any, joint: int, points: np.ndarray, parent: np.ndarray | None
    ) -> JointScores:
        """Scores of ``points`` ``(M, 3)`` mm of ``joint`` whose parent end is ``parent``
        (``(3,)`` shared, ``(M, 3)`` per particle, or None for a root)."""

    def outline(self, joint: int, scores: JointScores) -> np.ndarray:
        """``(M, 4, 2)`` corners of what was scored, for display."""

    def frames(self, observation: Any) -> tuple[ViewFrame, ...]:
        """Each view's frame as :meth:`observe` prepared it, in view order."""


class ViewFrame(NamedTuple):
    """One view's frame as its likelihood scores it.

    ``level``: the BGR frame at the view's pyramid level, ``scale`` times full size
    (jcmm_viz.cues: a full-size pixel ``u`` is ``(u + 0.5) * scale - 0.5`` there).
    ``foreground``: a window ``(x0, y0, x1, y1)`` of ``level`` -> ``(y1 - y0, x1 - x0)``
    bool, its pixels that are not the view's background; None when the view has no
    background model."""

    camera: Camera
    scale: float
    level: np.ndarray
    foreground: Callable[[np.ndarray], np.ndarray] | None


class _ViewObservation(NamedTuple):
    """What one view's :meth:`RectangleLikelihood.observe` prepares: the colour bins, the
    edge bins (worked out where the strips ask, :class:`~jcmm_viz.cues.LazyEdgeBins`; None
    without the edge cue) and the frame at the scoring level."""

    bins: Any
    edges: LazyEdgeBins | None
    level: np.ndarray


class RectangleLikelihood:
    """Section 3.2 on one camera: the weighted colour histogram of the ArmHeight px rectangle
    from the parent's projection to the joint's, against the frame-0 appearance (a square
    patch around a root's projection). A particle that, or whose parent, projects behind the
    camera or outside the image scores ``-inf``.

    The frame is scored at the appearance's pyramid level (``appearance.scale``); what the
    scores carry for display (pixels, outlines) is at full resolution."""

    def __init__(
        self,
        camera: Camera,
        appearance: AppearanceModel,
        up: np.ndarray | None = None,
        context_weight: float = 0.0,
        edge_weight: float = 0.0,
        edge_threshold: float = 60.0,
    ):
        self.camera = camera
        self.appearance = appearance
        self.scale = float(appearance.scale)
        self.arm_height = float(appearance.arm_height) / self.scale
        self.up = None if up is None else np.asarray(up, np.float64)
        self.context_weight = float(context_weight)
        self.edge_weight = float(edge_weight)
        self.edge_threshold = float(edge_threshold)

    def observe(self, image: np.ndarray) -> _ViewObservation:
        # once, for the colours, edges and frames(); a kept frame is at its level already
        level = at_level(image, self.camera.image_size, self.scale)
        bins = self.appearance.level_bins(level)
        edges = LazyEdgeBins(level, self.edge_threshold) if self.edge_weight > 0 else None
        return _ViewObservation(bins, edges, level)

    def frames(self, observation: _ViewObservation) -> tuple[ViewFrame, ...]:
        binner = self.appearance.binner
        level = observation.level
        test = getattr(binner, "foreground_in", None)
        foreground = None if test is None else (lambda window: test(level, window))
        return (ViewFrame(self.camera, self.scale, level, foreground),)

    def _visible(self, uv: np.ndarray, in_front: np.ndarray) -> np.ndarray:
        return in_front & self.camera.in_image(uv)

    def score(
        self, observation, joint: int, points: np.ndarray, parent: np.ndarray | None
    ) -> JointScores:
        uv, in_front = self.camera.project(points)
        visible = self._visible(uv, in_front)
        level_uv = to_level(uv, self.scale)
        observation, edges, _ = observation
        if parent is None:
            ll, parts = self.appearance.log_likelihood_parts(
                observation, joint, level_uv, level_uv, visible, root=True
            )
            if self.context_weight > 0 and self.up is not None:
                context = self.context_weight * self._context(observation, joint, points)
                ll = ll + context
                parts = {**parts, "context": np.where(np.isfinite(ll), context, 0.0)}
            return JointScores(ll, visible, uv, None, parts)
        parent_uv, parent_front = self.camera.project(parent)
        visible &= self._visible(parent_uv, parent_front)
        level_parent = to_level(parent_uv, self.scale)
        ll, parts = self.appearance.log_likelihood_parts(
            observation, joint, level_parent, level_uv, visible
        )
        if edges is not None:
            edge = self.edge_weight * self._edges(edges, joint, level_parent, level_uv)
            ll = ll + edge
            parts = {**parts, "edges": np.where(np.isfinite(ll), edge, 0.0)}
        return JointScores(ll, visible, uv, parent_uv, parts)

    def _edges(self, edges, joint: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``(M,)`` px of the limb's length along which its two borders (strips
        :data:`EDGE_STRIP_PX` thick at the frame-0 half-width from the axis) hold an edge
        running along the limb, at the scoring level."""
        a = np.ascontiguousarray(np.broadcast_to(a, b.shape), np.float64)
        b = np.ascontiguousarray(b, np.float64)
        _, n, _ = rect_axes(a, b)
        gaps = self.appearance.cap_gaps or {}
        offset = gaps.get(joint, 0.5 * self.appearance.arm_height)
        weights = edge_alignment(n)
        total = np.zeros(len(b))
        reach = 0.5 * EDGE_STRIP_PX + 2.0  # a strip's half-height, and the kernel's rounding
        for side in (1.0, -1.0):
            shift = side * offset * n
            ends = np.concatenate([a + shift, b + shift])
            ends = ends[np.isfinite(ends).all(axis=1)]
            if len(ends):
                (x0, y0), (x1, y1) = ends.min(axis=0) - reach, ends.max(axis=0) + reach
                bins = edges.covering(x0, y0, x1, y1)
            else:
                bins = edges.bins
            hist = rect_histograms(bins, EDGE_ORIENTATIONS + 1, a + shift, b + shift, EDGE_STRIP_PX)
            total += np.einsum("mk,mk->m", hist, weights)
        return np.where(np.isfinite(total), total / EDGE_STRIP_PX, 0.0)

    def context_rectangle(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Full-resolution pixels ``(M, 2)`` of the ends of the rectangle above each root
        point (:data:`ROOT_CONTEXT_MM` along ``up``); NaN behind the camera."""
        lo, hi = ROOT_CONTEXT_MM
        a, a_front = self.camera.project(points + lo * self.up)
        b, b_front = self.camera.project(points + hi * self.up)
        bad = ~(a_front & b_front)
        a[bad] = np.nan
        b[bad] = np.nan
        return a, b

    def _context(self, observation, joint: int, points: np.ndarray) -> np.ndarray:
        a, b = self.context_rectangle(np.atleast_2d(points))
        return self.appearance.context_log_likelihood(
            observation, joint, to_level(a, self.scale), to_level(b, self.scale)
        )

    def outline(self, joint: int, scores: JointScores) -> np.ndarray:
        uv = scores.projected
        if scores.parent_px is None:
            h = self.arm_height
            return rect_corners(uv - (h, 0), uv + (h, 0), 2 * h)
        return rect_corners(np.broadcast_to(scores.parent_px, uv.shape), uv, self.arm_height)


#: Views that always count for a particle, whatever ``multi_view_trim`` says.
MIN_COUNTED_VIEWS = 3


class MultiViewLikelihood:
    """The sum over calibrated views of their likelihoods (the views are independent given the
    pose): ``log P(z | x) = sum over the views that see x of log P_v(z_v | x)``.

    A view that cannot see a particle (behind its camera, or the rectangle outside its image)
    **abstains** for it instead of vetoing it; a particle no view sees scores ``-inf``. The
    observation is one image per view, in view order. What is drawn of a particle
    (``projected``, ``outline``) is the first view's.

    With the log-odds score a view that abstains gives up its (mostly positive) evidence, so
    particles gain nothing by leaving a view; with the paper's Bhattacharyya score every term
    is ``<= 0``, so leaving a view *raises* a particle's score: use log-odds with several views.

    **Outvoted views** (``trim``, the ``multi_view_trim`` knob): for each particle seen by at
    least ``trim + 3`` views, its ``trim`` lowest-scoring views abstain too (the lowest index
    first on a tie), so at least three views always count. A view whose calibration, timing or
    background misleads it about one particle then costs that particle nothing, instead of
    dragging the sum: on the real footage one view in four (cam02) does (without it the
    wrist was 37 mm, with it 43), and trimming one view per particle gave 36 mm without
    knowing which (docs/real-footage-experiments.md). With two or three views nothing is trimmed: on the
    rendered 3-view clips leaving two views cost 12.2 -> 14.6 mm at the wrist.

    The components of the scores are each view's, prefixed by its name (``names``, in view
    order; default ``C1``, ``C2``, ...): ``C1/colour``, ``C2/foreground``, ...; a view that
    abstains for a particle (unseen or outvoted) contributes 0 to its components, as to its
    total.
    """

    def __init__(
        self,
        views: tuple[RectangleLikelihood, ...],
        names: Sequence[str] | None = None,
        *,
        trim: int = 0,
    ):
        if len(views) < 2:
            raise ValueError("a multi-view likelihood needs at least two views")
        if trim < 0:
            raise ValueError(f"trim must be >= 0, got {trim}")
        self.trim = int(trim)
        self.views = tuple(views)
        names = tuple(f"C{i + 1}" for i in range(len(views))) if names is None else names
        if len(names) != len(self.views) or len(set(names)) != len(names):
            raise ValueError(f"{len(self.views)} views need as many distinct names: {names}")
        self.names = tuple(str(name) for name in names)
        self._pool = ThreadPoolExecutor(len(views) - 1, thread_name_prefix="jcmm-viz-view")

    def observe(self, images) -> tuple:
        if len(images) != len(self.views):
            raise ValueError(f"{len(images)} images for {len(self.views)} views")
        # Each view prepares its own frame (the downscale) in parallel, as
        # they score: nothing is shared between views.
        pending = [
            self._pool.submit(view.observe, image)
            for view, image in zip(self.views[1:], images[1:], strict=True)
        ]
        first = self.views[0].observe(images[0])
        return (first, *(future.result() for future in pending))

    def frames(self, observation) -> tuple[ViewFrame, ...]:
        return tuple(
            frame
            for view, obs in zip(self.views, observation, strict=True)
            for frame in view.frames(obs)
        )

    def score(self, observation, joint, points, parent) -> JointScores:
        # The views score in parallel (the histogram kernel releases the GIL), the calling
        # thread taking the first; the sum is taken in view order, so the bits do not depend
        # on which thread finished first.
        pending = [
            self._pool.submit(view.score, obs, joint, points, parent)
            for view, obs in zip(self.views[1:], observation[1:], strict=True)
        ]
        every = [self.views[0].score(observation[0], joint, points, parent)]
        every += [future.result() for future in pending]
        first = every[0]
        counted = np.stack([s.visible & np.isfinite(s.log_likelihoods) for s in every])
        seen = counted.any(axis=0)  # before outvoting: an outvoted view still saw it
        if self.trim:
            counted = self._outvote(counted, every)
        total = np.zeros(len(points))
        parts: dict[str, np.ndarray] = {}
        for name, scores, counts in zip(self.names, every, counted, strict=True):
            total += np.where(counts, scores.log_likelihoods, 0.0)
            for cue, part in scores.components.items():
                parts[f"{name}/{cue}"] = np.where(counts, part, 0.0)
        return JointScores(
            np.where(seen, total, -np.inf), seen, first.projected, first.parent_px, parts
        )

    def _outvote(self, counted: np.ndarray, every: list[JointScores]) -> np.ndarray:
        """``counted`` ``(V, M)`` less, for each particle counted by ``trim + 3`` views or
        more, its ``trim`` lowest-scoring views (a stable sort: the lowest index first on a
        tie), in place."""
        eligible = counted.sum(axis=0) >= self.trim + MIN_COUNTED_VIEWS
        if not eligible.any():
            return counted
        scores = np.stack([s.log_likelihoods for s in every])
        ranked = np.argsort(np.where(counted, scores, np.inf), axis=0, kind="stable")
        columns = np.flatnonzero(eligible)
        for row in ranked[: self.trim]:
            counted[row[columns], columns] = False
        return counted

    def outline(self, joint: int, scores: JointScores) -> np.ndarray:
        return self.views[0].outline(joint, scores)
