"""The trackers: JCMMPF (the joint-chain particle filter, Eqn 3-8) and SPF (the standard
particle filter over all N^K joint combinations, section 4.3).

Both are steppable objects (``step(frame, image)`` returns a :class:`~jcmm_viz.events.FrameEvent`)
built on an :class:`ArmModel` (camera, joint tree, bone lengths, appearance), apart from the
algorithm, and on :class:`~jcmm_viz.parts.Parts` chosen at construction by
:func:`~jcmm_viz.parts.compose`. A step is a sequence of named stages calling those parts;
JCMMPF and SPF share every part and differ in how SPF forms and weighs the combinations.
Nothing here knows ground truth, observers, or how the events are shown or stored: the driver
(:func:`jcmm_viz.pipeline.track`) does.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from jcmm_viz.camera import Camera
from jcmm_viz.config import TrackerConfig
from jcmm_viz.cues import (
    Background,
    ForegroundBinner,
    at_level,
    level_of,
    pyramid_scale,
    to_level,
)
from jcmm_viz.errors import TrackingError
from jcmm_viz.events import CombinationStep, FrameEvent, JointStep
from jcmm_viz.likelihood import AppearanceModel, ColourBinner, EmptyReferenceError
from jcmm_viz.motion import effective_sample_size, systematic_resample
from jcmm_viz.parts import Parts, RootMotion, check_combinations, compose, tracked_joints
from jcmm_viz.scoring import (
    ROOT_CONTEXT_MM,
    JointScores,
    MultiViewLikelihood,
    RectangleLikelihood,
)
from jcmm_viz.skeleton import Skeleton

__all__ = ["ArmModel", "JCMMPF", "SPF", "make_filter"]

_ZERO3 = np.zeros(3)
_NAN3 = np.full(3, np.nan)


@dataclass(frozen=True, eq=False)
class ArmModel:
    """What the filters know of the scene: the calibrated camera, the joint tree, the bone
    lengths and appearance measured at frame 0, and the pose the track starts from."""

    camera: Camera
    skeleton: Skeleton
    bone_lengths: np.ndarray  # (K,), NaN at roots
    start_pose: np.ndarray  # (K, 3)
    appearance: AppearanceModel

    #: The other views of a multi-view clip: ``(camera, appearance)`` each, learnt from that
    #: view's own frame-0 image; empty for one view.
    other_views: tuple[tuple[Camera, AppearanceModel], ...] = ()
    #: The scene's up (unit, world), the mean of the cameras' up directions, and the weight
    #: of the rectangle above a root (``root_context``) in the root's score.
    up: np.ndarray | None = None
    context_weight: float = 0.0
    #: The edge cue's weight and gradient threshold (weight 0: no edge cue).
    edges: tuple[float, float] = (0.0, 60.0)
    #: Every view's name, in view order (``clip.views[i].name``): the prefixes of a
    #: multi-view likelihood's components; empty: ``C1``, ``C2``, ...
    view_names: tuple[str, ...] = ()
    #: How many of each particle's worst-scoring views abstain (``multi_view_trim``).
    trim: int = 0

    @classmethod
    def build(
        cls,
        camera: Camera | Sequence[Camera],
        skeleton: Skeleton,
        reference_image: np.ndarray | Sequence[np.ndarray],
        reference_pose: np.ndarray,
        config: TrackerConfig,
        start_pose: np.ndarray | None = None,
        backgrounds: Sequence[Background | None] | None = None,
        view_names: Sequence[str] | None = None,
    ) -> ArmModel:
        """Bone lengths and appearance from ``reference_image`` with its complete ground
        truth ``reference_pose`` (frame 0); the track starts from ``start_pose`` (default
        the reference pose). For several views, ``camera`` and ``reference_image`` are
        sequences in view order and each view learns its own appearance from its own image.
        ``backgrounds``: one background per view (full size or at the view's scoring
        level; None for a view without), for the foreground cue; None without it.
        ``view_names``: every view's name, in view order (what the components of a
        multi-view likelihood are prefixed with)."""
        cameras = (camera,) if isinstance(camera, Camera) else tuple(camera)
        images = (
            (reference_image,)
            if isinstance(reference_image, np.ndarray)
            else tuple(reference_image)
        )
        if len(images) != len(cameras) or not cameras:
            raise ValueError(f"{len(cameras)} cameras but {len(images)} reference images")
        reference_pose = np.asarray(reference_pose, dtype=np.float64)
        if backgrounds is not None and len(backgrounds) != len(cameras):
            raise ValueError(f"{len(cameras)} cameras but {len(backgrounds)} backgrounds")
        names = () if view_names is None else tuple(str(name) for name in view_names)
        if names and len(names) != len(cameras):
            raise ValueError(f"{len(cameras)} cameras but {len(names)} view names")

        def learn(view: int):
            return _learn_appearance(
                cameras[view], skeleton, images[view], reference_pose, config,
                names[view] if names else str(view + 1), len(cameras),
                None if backgrounds is None else backgrounds[view],
            )  # fmt: skip

        if len(cameras) == 1:
            appearances = [learn(0)]
        else:  # each view its own (OpenCV and numpy release the GIL); errors in view order
            with ThreadPoolExecutor(len(cameras), thread_name_prefix="jcmm-viz-build") as pool:
                appearances = list(pool.map(learn, range(len(cameras))))
        lengths = skeleton.bone_lengths(reference_pose)
        start = reference_pose if start_pose is None else np.asarray(start_pose, dtype=np.float64)
        others = tuple(zip(cameras[1:], appearances[1:], strict=True))
        return cls(
            cameras[0], skeleton, lengths, start.copy(), appearances[0], others,
            scene_up(cameras), config.root_context if len(cameras) > 1 else 0.0,
            edges=(config.edge_weight, config.edge_threshold), view_names=names,
            trim=config.multi_view_trim,
        )  # fmt: skip

    @property
    def cameras(self) -> tuple[Camera, ...]:
        """Every view's camera, in view order."""
        return (self.camera,) + tuple(camera for camera, _ in self.other_views)

    def likelihood(self) -> RectangleLikelihood | MultiViewLikelihood:
        """Section 3.2 on this model's camera and appearance; summed over the views of a
        multi-view model (less each particle's ``trim`` worst views)."""
        first = RectangleLikelihood(
            self.camera, self.appearance, self.up, self.context_weight, *self.edges
        )
        if not self.other_views:
            return first
        others = [
            RectangleLikelihood(cam, appearance, self.up, self.context_weight, *self.edges)
            for cam, appearance in self.other_views
        ]
        return MultiViewLikelihood((first, *others), self.view_names or None, trim=self.trim)


def _learn_appearance(camera, skeleton, image, pose, config, view: str, views: int, background):
    """One view's frame-0 appearance, at the view's scoring level (``max_image_side``) and
    with the foreground bin when there is a ``background``; every joint must be in front and
    in the image. ``view`` names the view in errors (of ``views``)."""
    where = f"view {view}: " if views > 1 else ""
    pixels, in_front = camera.project(pose)
    if not in_front.all():
        raise TrackingError(f"{where}a frame-0 joint is behind the camera")
    inside = camera.in_image(pixels)
    if not inside.all():
        names = [n for n, ok in zip(skeleton.joints, inside, strict=True) if not ok]
        raise TrackingError(
            f"{where}frame 0 shows {', '.join(names)} outside the image: no appearance to learn"
        )
    binner = ColourBinner(
        config.colour_space, config.rgb_bins, tuple(config.hs_bins), config.v_bins
    )
    arm_height = config.arm_height_for(views)
    scale = pyramid_scale(camera.image_size, config.max_image_side)
    if background is not None:
        background = _at_level(background, camera.image_size, scale, where)
        binner = ForegroundBinner(binner, background, config.foreground_threshold)
    level = at_level(image, camera.image_size, scale)
    try:
        model = AppearanceModel.from_frame(
            level,
            to_level(pixels, scale),
            skeleton.parents,
            binner=binner,
            arm_height=arm_height * scale,
            likelihood_lambda=config.likelihood_lambda,
            end_cap=config.end_cap,
            end_cap_length=config.end_cap_length,
            end_cap_weight=config.end_cap_weight,
            score=config.score,
        )
    except EmptyReferenceError as exc:
        name = skeleton.joints[exc.joint]
        if scale == 1.0:
            raise TrackingError(
                f"{where}frame 0's rectangle of {name} covers no pixel of the image"
            ) from None
        w, h = level.shape[1], level.shape[0]
        width, height = camera.image_size
        raise TrackingError(
            f"{where}frame 0's rectangle of {name} covers no pixel of the image scored at "
            f"{w}x{h} px (the {width}x{height} frames halved to --max-image-side "
            f"{config.max_image_side}): raise it, or 0 scores the full size"
        ) from None
    if scale != 1.0:
        model = dataclasses.replace(model, scale=scale)
    row_step = config.multi_view_row_step if views > 1 else config.row_step
    if row_step > 1 and arm_height * scale >= STEPPED_HEIGHT_PX:
        model = dataclasses.replace(model, row_step=row_step)
    if config.root_context > 0 and views > 1:
        # Learnt along this camera's own up (straight up in its image), scored along the
        # scene's (ArmModel.up). Measured on the real footage (wrist, seeds 0-2): 50.5 mm so;
        # 129 mm learning along the scene's up too, 60 mm scoring along each camera's too.
        up = scene_up((camera,))
        lo, hi = ROOT_CONTEXT_MM
        contexts = {}
        for j, p in enumerate(skeleton.parents):
            if p < 0:
                a, b = (camera.project(pose[j] + d * up)[0] for d in (lo, hi))
                contexts[j] = (to_level(a, scale), to_level(b, scale))
        model = model.with_context(level, contexts)
    return model


def scene_up(cameras: Sequence[Camera]) -> np.ndarray:
    """The scene's up direction (unit, world): the mean of the cameras' image-up
    directions (cameras stand upright, whatever their tilt)."""
    up = np.mean([-np.asarray(cam.R)[1] for cam in cameras], axis=0)
    return up / np.linalg.norm(up)


#: The rectangles of a view are sampled every ``row_step`` (one view) or
#: ``multi_view_row_step`` (several) rows only when they are at least this high at the
#: scoring level: measured, 20 px rectangles sampled every third row track as well as whole
#: ones (3 rendered views: 14.5 mm wrist either way; one view, five rendered clips: 42-44
#: against 43-45 mm over seeds 0-2), while 10 px ones lost a little on the real footage
#: (wrist 50.5 -> 52.9 mm).
STEPPED_HEIGHT_PX = 15.0


def _at_level(background: Background, image_size, scale: float, where: str) -> Background:
    """A view's background at its scoring level: given at full size (averaged down) or at
    the level already."""
    shape = background.image.shape[1::-1]
    already = level_of(shape, image_size, scale)
    if already is None:
        raise TrackingError(
            f"{where}the background is {shape[0]}x{shape[1]}, not the camera's "
            f"{image_size[0]}x{image_size[1]}"
        )
    return background if already else background.scaled(scale)


class _FilterBase:
    """What JCMMPF and SPF share: the parts, the RNG, the per-joint speed models, the
    estimate history and the stages that do not depend on how particles are combined."""

    def __init__(
        self,
        model: ArmModel,
        config: TrackerConfig,
        *,
        rng: np.random.Generator | int | None = None,
        parts: Parts | None = None,
    ):
        self.model = model
        self.config = config
        self.parts = parts or compose(config, model.cameras, model.likelihood())
        self.rng = np.random.default_rng(config.seed if rng is None else rng)
        self.tracked = tracked_joints(model.skeleton, config.track_root)
        self.speed = {j: self.parts.predict.new_speed_model() for j in self.tracked}
        self.estimate = model.start_pose.copy()
        self.velocity = np.zeros_like(self.estimate)
        self.t = 0  # frames since the start
        # The last frame as the likelihood saw it, and each tracked root's image motion
        # since then (RootFlow; empty without it and at the start frame).
        self._previous_frames = None
        self.root_motion: dict[int, RootMotion] = {}
        n = config.particles
        self.particles = {j: np.repeat(model.start_pose[j][None], n, axis=0) for j in self.tracked}
        sk = model.skeleton
        # A joint that is not tracked stays at its start position (Eqn 13): one step for all.
        self._held = {
            j: _held_step(j, sk, model.start_pose[j], model.camera.project(model.start_pose[j])[0])
            for j in range(len(sk.joints))
            if j not in self.tracked
        }

    # -- stages shared by both filters --------------------------------------------------
    def _observe(self, image) -> object:
        """The likelihood's observation of ``image``, and each tracked root's image motion
        from the last frame to this one (RootFlow, before anything is predicted)."""
        likelihood = self.parts.likelihood
        observation = likelihood.observe(image)
        if self.parts.root_flow is None:
            return observation
        frames = likelihood.frames(observation)
        previous, self._previous_frames = self._previous_frames, frames
        self.root_motion = {}
        if previous is not None:
            for j in self.tracked:
                if self.model.skeleton.parents[j] < 0:
                    self.root_motion[j] = self.parts.root_flow(previous, frames, self.estimate[j])
        return observation

    def _sphere(self, joint: int, estimate: np.ndarray) -> tuple[np.ndarray, float]:
        """The constraint sphere of ``joint`` at this frame: centre and radius (NaN for a root)."""
        p = self.model.skeleton.parents[joint]
        if p < 0:
            return _NAN3, float("nan")
        return estimate[p], float(self.model.bone_lengths[joint])

    def _predict(self, joint: int, parent_speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eqn 9 with Eqn 11-12's mu, or a root's image-motion step (RootFlow) where it
        found one: ``(predicted particles, mu)``."""
        root = self.model.skeleton.parents[joint] < 0
        motion = self.root_motion.get(joint) if root else None
        if motion is not None and motion.found:
            mu = motion.step
            predicted = self.parts.predict(
                self.particles[joint], mu, root=True, rng=self.rng, flow=True
            )
            return predicted, mu
        mu = self.speed[joint].predict(parent_speed) if self.t > 0 else np.zeros(3)
        predicted = self.parts.predict(self.particles[joint], mu, root=root, rng=self.rng)
        return predicted, mu

    def _followed(self, joint: int, estimate, particles) -> tuple[np.ndarray, np.ndarray]:
        """A root's estimate at its last one plus its measured image-motion step, its cloud
        moved with it (FollowImageMotion, when composed and a step was found); any other
        joint's as it was."""
        motion = self.root_motion.get(joint)
        if self.parts.follow_root is None or motion is None or not motion.found:
            return estimate, particles
        return self.parts.follow_root(particles, estimate, self.estimate[joint], motion.step)

    def _constrain(self, joint: int, points, centre, radius) -> np.ndarray:
        """Eqn 10 for a child, nothing for a root."""
        part = self.parts.constrain_root if np.isnan(radius) else self.parts.constrain
        return part(points, centre, radius, rng=self.rng)

    def _fallback_estimate(self, joint: int, mu, centre, radius) -> np.ndarray:
        """Every particle scored zero: the motion prediction of the last estimate, on the sphere."""
        guess = self.estimate[joint] + mu
        return self.parts.constrain(guess, centre, radius) if np.isfinite(radius) else guess

    def _bounded(self, joint: int, estimate: np.ndarray, frame: int) -> tuple[np.ndarray, bool]:
        """A root's estimate held in the scene (RootStepBound); every estimate finite."""
        bounded = False
        if self.model.skeleton.parents[joint] < 0:
            estimate, bounded = self.parts.bound_root(estimate, self.estimate[joint])
        if not np.all(np.isfinite(estimate)):
            name = self.model.skeleton.joints[joint]
            raise TrackingError(f"the estimate of {name} became non-finite at frame {frame}")
        return estimate, bounded

    def _advance(self, new_estimate: np.ndarray) -> None:
        """The frame is done: speeds v_t = x_t - x_{t-1} into every speed model (Eqn 11)."""
        if self.t > 0:
            self.velocity = new_estimate - self.estimate
            for j in self.tracked:
                p = self.model.skeleton.parents[j]
                parent_v = self.velocity[p] if p >= 0 else _ZERO3
                self.speed[j].update(self.velocity[j], parent_v)
        self.estimate = new_estimate
        self.t += 1

    def _joint_step(
        self, j, predicted, particles, scores, weights, centre, radius, est, mu, ess,
        resampled, fallback, bounded,
    ) -> JointStep:  # fmt: skip
        """The event of joint j at this frame; ``scores`` are what the likelihood gave (or, for
        SPF, the marginal view of the combinations' scores)."""
        sk = self.model.skeleton
        return JointStep(
            joint=j,
            name=sk.joints[j],
            parent=sk.parents[j],
            particles_predicted=predicted,
            particles=particles,
            log_likelihoods=scores.log_likelihoods,
            weights=weights,
            visible=scores.visible,
            projected=scores.projected,
            rects=self.parts.likelihood.outline(j, scores),
            sphere_centre=centre,
            sphere_radius=radius,
            estimate=est,
            estimate_px=self.model.camera.project(est)[0],
            speed=mu,
            ess=ess,
            resampled=bool(resampled),
            fallback=fallback,
            bounded=bounded,
            log_likelihood_components=scores.components,
            image_motion=self._image_motion(j),
        )

    def _image_motion(self, joint: int) -> dict[int, np.ndarray]:
        """What a root's image-motion step was measured from: view -> its ``(M, 2, 2)``
        tracks; empty where the step was not used (none found, or not a root)."""
        motion = self.root_motion.get(joint)
        if motion is None or not motion.found:
            return {}
        return {
            v: np.stack([m.starts, m.ends], axis=1) for v, m in enumerate(motion.views) if m.found
        }

    def _event(self, frame, time, steps, estimate, combinations=None) -> FrameEvent:
        k = len(self.model.skeleton.joints)
        return FrameEvent(
            frame=frame,
            time=time,
            joints=tuple(steps[j] for j in range(k)),
            estimate=estimate,
            # Each joint's step projected its own estimate.
            estimate_px=np.stack([steps[j].estimate_px for j in range(k)]),
            combinations=combinations,
        )


class JCMMPF(_FilterBase):
    """The joint-chain particle filter: N particles per joint, visited top-down (Eqn 3/13).

    Each joint's particles are predicted (Eqn 9, 11-12), constrained to the sphere around the
    parent's estimate at this frame (Eqn 10), scored (section 3.2) and weighted (Eqn 6),
    optionally refined, averaged (Eqn 7) and resampled when the ESS falls under
    ``resample_threshold * N``.
    """

    def __init__(self, model, config, *, rng=None, parts=None):
        super().__init__(model, config, rng=rng, parts=parts)
        n = config.particles
        self.weights = {j: np.full(n, 1.0 / n) for j in self.tracked}

    def step(self, frame: int, image: np.ndarray, *, time: float = 0.0) -> FrameEvent:
        observation = self._observe(image)
        estimate = self.estimate.copy()
        velocity = np.zeros_like(estimate)  # this frame's, for the children's Eqn 12
        steps: dict[int, JointStep] = {}
        for j in self.model.skeleton.order:
            if j in self._held:
                steps[j] = self._held[j]
                continue
            steps[j] = self._step_joint(j, frame, observation, estimate, velocity)
            estimate[j] = steps[j].estimate
            velocity[j] = estimate[j] - self.estimate[j]
        event = self._event(frame, time, steps, estimate)
        self._advance(estimate)
        return event

    def _step_joint(self, j, frame, observation, estimate, velocity) -> JointStep:
        p = self.model.skeleton.parents[j]
        centre, radius = self._sphere(j, estimate)
        predicted, mu = self._predict(j, velocity[p] if p >= 0 else _ZERO3)
        particles = self._constrain(j, predicted, centre, radius)
        parent = estimate[p] if p >= 0 else None
        scores = self._score(observation, j, particles, parent)
        start = self.t == 0
        weights, ok = self.parts.weigh(None if start else self.weights[j], scores.log_likelihoods)
        if ok and not start and self.parts.refine is not None:
            particles, scores, weights = self.parts.refine(
                particles,
                scores,
                weights,
                lambda points: self._constrain(j, points, centre, radius),
                lambda points: self._score(observation, j, points, parent),
                self.rng,
            )
        if start:  # the pose is given at the start frame, nothing to weigh yet
            est = self.model.start_pose[j].copy()
        elif not ok:
            weights = self.weights[j]
            est = self._fallback_estimate(j, mu, centre, radius)
        else:
            est, particles = self.parts.estimate(
                particles, weights, centre, radius, self.estimate[j]
            )
            est, particles = self._followed(j, est, particles)
        held, bounded = self._bounded(j, est, frame)
        if bounded:
            particles = self.parts.bound_root.recentre(particles, est, held)
        est = held
        kept, self.weights[j], ess, resampled = self.parts.resample(particles, weights, self.rng)
        self.particles[j] = kept
        return self._joint_step(
            j, predicted, particles, scores, weights, centre, radius, est, mu, ess,
            resampled, not ok, bounded,
        )  # fmt: skip

    def _score(self, observation, j, points, parent) -> JointScores:
        """The likelihood of joint j's particles, with the children's look-ahead if composed."""
        scores = self.parts.likelihood.score(observation, j, points, parent)
        if self.parts.lookahead is None or self.t == 0:
            return scores
        model = self.model
        children = tuple(
            (c, self.estimate[c] + self.velocity[c], float(model.bone_lengths[c]))
            for c in model.skeleton.children(j)
        )
        extra = self.parts.lookahead(self.parts.likelihood, observation, points, children)
        total = scores.log_likelihoods + extra
        components = dict(scores.components)
        if children:  # observation only: the look-ahead's share of the total
            components["lookahead"] = np.where(np.isfinite(total), extra, 0.0)
        return JointScores(total, scores.visible, scores.projected, scores.parent_px, components)


class SPF(_FilterBase):
    """The standard particle filter of section 4.3 over the N^K joint combinations.

    Each tracked joint keeps N particles moved by the same motion model. Every combination
    (one particle per joint) is a full pose: its joints are pushed onto the spheres around
    *that combination's* parent positions, top-down, and each child rectangle is drawn from
    that combination's own parent particle. The combination weights give the estimate (Eqn 7
    over combinations), and N combinations are resampled every frame to carry on, so the
    prior of Eqn 6 is uniform and the weights are the normalised likelihoods.

    Unlike JCMMPF, all joints are predicted before any is estimated, so Eqn 12 uses the
    parent's speed of the previous frame; the look-ahead and refinement parts are JCMMPF's
    only (the combinations already score every child from its own parent).

    In the events, a joint's ``particles``/``rects`` show its N particles pushed onto the
    sphere around the parent's estimate, and ``weights`` are the marginal weights (summed
    over the other joints' particles); the combination weights are in ``combinations``.
    """

    def __init__(self, model, config, *, rng=None, parts=None):
        check_combinations(model.skeleton, config)
        super().__init__(model, config, rng=rng, parts=parts)
        n, k = config.particles, len(self.tracked)
        # No tracked joint (the clip is its held root): one empty combination.
        grids = np.indices((n,) * k).reshape(k, -1).T if k else np.zeros((1, 0), np.intp)
        self.combination_index = np.ascontiguousarray(grids)  # (C, K)
        self.axis = {j: a for a, j in enumerate(self.tracked)}

    def step(self, frame: int, image: np.ndarray, *, time: float = 0.0) -> FrameEvent:
        observation = self._observe(image)
        predicted, mus = {}, {}
        for j in self.tracked:
            p = self.model.skeleton.parents[j]
            predicted[j], mus[j] = self._predict(j, self.velocity[p] if p >= 0 else _ZERO3)
        positions, centres, scores = self._combine(observation, predicted)
        combo_ll = np.zeros(len(self.combination_index))
        for s in scores.values():
            combo_ll += s.log_likelihoods
        if self.t == 0:
            weights, ok = self.parts.weigh(None, combo_ll)
        else:
            weights, ok = self.parts.weigh.uniform_prior(combo_ll)
        estimate, bounded = self._estimate_all(frame, positions, centres, weights, mus, ok)
        # Eqn 7's combinations are resampled every frame, whatever their ESS.
        ess = effective_sample_size(weights)
        chosen = systematic_resample(weights, self.config.particles, rng=self.rng)
        steps = dict(self._held)
        for j in self.tracked:
            steps[j] = self._marginal_step(
                j, predicted[j], scores[j], weights, estimate, mus[j], ess, not ok, bounded[j]
            )
            self.particles[j] = positions[j][chosen]
        combos = CombinationStep(self.tracked, self.combination_index, weights, combo_ll)
        event = self._event(frame, time, steps, estimate, combos)
        self._advance(estimate)
        return event

    def _combine(self, observation, predicted):
        """Every combination's joint positions, top-down, and their scores. A joint's
        positions depend only on its own and its ancestors' indices, so a joint whose parent
        is held needs only its N distinct positions scored."""
        idx = self.combination_index
        sk = self.model.skeleton
        likelihood = self.parts.likelihood
        positions: dict[int, np.ndarray] = {}
        centres: dict[int, np.ndarray | None] = {}
        scores: dict[int, JointScores] = {}
        for j in self.tracked:
            p = sk.parents[j]
            sel = idx[:, self.axis[j]]
            if p < 0:
                positions[j] = predicted[j][sel]
                centres[j] = None
                scores[j] = likelihood.score(observation, j, positions[j], None)
            elif p in positions:
                centres[j] = positions[p]
                radius = float(self.model.bone_lengths[j])
                positions[j] = self._constrain(j, predicted[j][sel], centres[j], radius)
                scores[j] = likelihood.score(observation, j, positions[j], centres[j])
            else:  # the parent is held: one sphere for all
                radius = float(self.model.bone_lengths[j])
                own = self._constrain(j, predicted[j], self.estimate[p], radius)
                s = likelihood.score(observation, j, own, self.estimate[p])
                positions[j] = own[sel]
                centres[j] = np.broadcast_to(self.estimate[p], positions[j].shape)
                scores[j] = JointScores(
                    s.log_likelihoods[sel], s.visible[sel], s.projected[sel], s.parent_px,
                    {name: part[sel] for name, part in s.components.items()},
                )  # fmt: skip
        return positions, centres, scores

    def _estimate_all(self, frame, positions, centres, weights, mus, ok):
        """Eqn 7 over the combinations, joint by joint top-down (each on its sphere around its
        parent's estimate); a joint's combination positions may be mirrored by the estimator."""
        estimate = self.estimate.copy()
        bounded = {}
        for j in self.tracked:
            centre, radius = self._sphere(j, estimate)
            if self.t == 0:
                est = self.model.start_pose[j].copy()
            elif not ok:
                est = self._fallback_estimate(j, mus[j], centre, radius)
            else:
                own_centres = positions[j] if centres[j] is None else np.asarray(centres[j])
                est, positions[j] = self.parts.estimate(
                    positions[j], weights, centre, radius, self.estimate[j], own_centres
                )
                est, positions[j] = self._followed(j, est, positions[j])
            estimate[j], bounded[j] = self._bounded(j, est, frame)
            if bounded[j]:
                positions[j] = self.parts.bound_root.recentre(positions[j], est, estimate[j])
        return estimate, bounded

    def _marginal_step(self, j, predicted, scores, weights, estimate, mu, ess, fallback, bounded):
        """The event of joint j: its N particles on the sphere around the parent's estimate,
        with their marginal weights, best log-likelihoods and any-visible flags."""
        n = self.config.particles
        sel = self.combination_index[:, self.axis[j]]
        marginal = np.bincount(sel, weights=weights, minlength=n)
        ll_max = np.full(n, -np.inf)
        np.maximum.at(ll_max, sel, scores.log_likelihoods)
        visible = np.zeros(n, bool)
        np.logical_or.at(visible, sel, scores.visible)
        centre, radius = self._sphere(j, estimate)
        root = np.isnan(radius)
        shown = predicted if root else self.parts.constrain(predicted, centre, radius)
        camera = self.model.camera
        uv = camera.project(shown)[0]
        parent_px = None if root else camera.project(centre)[0]
        display = JointScores(ll_max, visible, uv, parent_px, _best_parts(sel, scores, ll_max))
        return self._joint_step(
            j, predicted, shown, display, marginal, centre, radius, estimate[j], mu, ess,
            True, fallback, bounded,
        )  # fmt: skip


def _best_parts(sel: np.ndarray, scores: JointScores, best: np.ndarray) -> dict[str, np.ndarray]:
    """The components of each particle's best combination (the one whose log-likelihood
    ``best`` is), for SPF's marginal view; 0 where the particle scored zero everywhere."""
    if not scores.components:
        return {}
    ll = scores.log_likelihoods
    order = np.lexsort((ll, sel))  # by particle, then by log-likelihood
    last = np.flatnonzero(np.diff(sel[order], append=len(best)))  # each particle's best
    which = np.full(len(best), -1)
    which[sel[order][last]] = order[last]
    scored = np.isfinite(best) & (which >= 0)
    return {
        name: np.where(scored, part[np.maximum(which, 0)], 0.0)
        for name, part in scores.components.items()
    }


_EMPTY3 = np.zeros((0, 3))


def _held_step(j: int, sk: Skeleton, position: np.ndarray, position_px: np.ndarray) -> JointStep:
    return JointStep(
        joint=j,
        name=sk.joints[j],
        parent=sk.parents[j],
        particles_predicted=_EMPTY3,
        particles=_EMPTY3,
        log_likelihoods=np.zeros(0),
        weights=np.zeros(0),
        visible=np.zeros(0, bool),
        projected=np.zeros((0, 2)),
        rects=np.zeros((0, 4, 2)),
        sphere_centre=_NAN3,
        sphere_radius=float("nan"),
        estimate=position.copy(),
        estimate_px=position_px.copy(),
        speed=np.zeros(3),
        ess=0.0,
        resampled=False,
        fallback=False,
    )


def make_filter(model: ArmModel, config: TrackerConfig) -> JCMMPF | SPF:
    """The filter ``config.algorithm`` names, seeded by ``config.seed``."""
    return (SPF if config.algorithm == "spf" else JCMMPF)(model, config)
