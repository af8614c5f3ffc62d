"""The trackers: JCMMPF (the joint-chain particle filter, Eqn 3-8) and SPF (the standard
particle filter over all N^K joint combinations, section 4.3).

Both are steppable objects (``step(frame, image)`` returns a :class:`~jcmm_viz.events.FrameEvent`)
built on an :class:`ArmModel` (camera, joint tree, bone lengths, appearance), apart from the
algorithm. :func:`track` drives one over a clip and yields the events. Nothing here knows how
the events are shown or stored.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from jcmm_viz.camera import Camera
from jcmm_viz.config import TrackerConfig
from jcmm_viz.errors import TrackingError
from jcmm_viz.events import CombinationStep, FrameEvent, JointStep
from jcmm_viz.likelihood import AppearanceModel, ColourBinner, rect_corners
from jcmm_viz.motion import (
    SpeedModel,
    effective_sample_size,
    normalise_log_weights,
    sphere_push,
    systematic_resample,
)
from jcmm_viz.skeleton import Skeleton

__all__ = ["ArmModel", "JCMMPF", "SPF", "make_filter", "track"]

_EMPTY3 = np.zeros((0, 3))
#: Branch weights closer to one half than this are a tie (see ``_branch_estimate``).
BRANCH_TIE = 0.25
_EMPTY2 = np.zeros((0, 2))
_EMPTY = np.zeros(0)
_NAN2 = np.full(2, np.nan)


@dataclass(frozen=True, eq=False)
class ArmModel:
    """What the filters know of the scene: the calibrated camera, the joint tree, the bone
    lengths and appearance measured at frame 0, and the pose the track starts from."""

    camera: Camera
    skeleton: Skeleton
    bone_lengths: np.ndarray  # (K,), NaN at roots
    start_pose: np.ndarray  # (K, 3)
    appearance: AppearanceModel

    @classmethod
    def build(
        cls,
        camera: Camera,
        skeleton: Skeleton,
        reference_image: np.ndarray,
        reference_pose: np.ndarray,
        config: TrackerConfig,
        start_pose: np.ndarray | None = None,
    ) -> ArmModel:
        """Bone lengths and appearance from ``reference_image`` with its complete ground
        truth ``reference_pose`` (frame 0); the track starts from ``start_pose`` (default
        the reference pose)."""
        reference_pose = np.asarray(reference_pose, dtype=np.float64)
        pixels, in_front = camera.project(reference_pose)
        if not in_front.all():
            raise TrackingError("a frame-0 joint is behind the camera")
        if not camera.in_image(pixels).all():
            names = [
                n for n, ok in zip(skeleton.joints, camera.in_image(pixels), strict=True) if not ok
            ]
            raise TrackingError(
                f"frame 0 shows {', '.join(names)} outside the image: no appearance to learn"
            )
        binner = ColourBinner(
            config.colour_space, config.rgb_bins, tuple(config.hs_bins), config.v_bins
        )
        appearance = AppearanceModel.from_frame(
            reference_image,
            pixels,
            skeleton.parents,
            binner=binner,
            arm_height=config.arm_height,
            likelihood_lambda=config.likelihood_lambda,
            end_cap=config.end_cap,
            end_cap_length=config.end_cap_length,
            end_cap_weight=config.end_cap_weight,
            score=config.score,
        )
        lengths = skeleton.bone_lengths(reference_pose)
        start = reference_pose if start_pose is None else np.asarray(start_pose, dtype=np.float64)
        return cls(camera, skeleton, lengths, start.copy(), appearance)


class _FilterBase:
    """What JCMMPF and SPF share: the RNG, the per-joint speed models, the estimate history."""

    def __init__(
        self,
        model: ArmModel,
        config: TrackerConfig,
        *,
        rng: np.random.Generator | int | None = None,
    ):
        self.model = model
        self.config = config
        self.rng = np.random.default_rng(config.seed if rng is None else rng)
        sk = model.skeleton
        self.tracked = tuple(j for j in sk.order if sk.parents[j] != -1 or config.track_root)
        self.speed = {
            j: SpeedModel(config.speed_model, config.speed_window, config.ridge, config.max_speed)
            for j in self.tracked
        }
        self.estimate = model.start_pose.copy()
        self.previous = model.start_pose.copy()
        self.velocity = np.zeros_like(self.estimate)
        self.t = 0  # frames since the start
        self._std = float(np.sqrt(config.sigma))
        self._root_std = float(np.sqrt(config.root_sigma))
        self._cam_centre = model.camera.centre_world
        # A joint that is not tracked stays at its start position: project it once.
        self._held_px = {
            j: model.camera.project(model.start_pose[j])[0]
            for j in range(len(sk.joints))
            if j not in self.tracked
        }

    # -- helpers -----------------------------------------------------------------------
    def _held_step(self, j: int) -> JointStep:
        return _held_step(j, self.model.skeleton, self.model.start_pose[j], self._held_px[j])

    def _predict(
        self, joint: int, particles: np.ndarray, parent_speed: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        mu = self.speed[joint].predict(parent_speed) if self.t > 0 else np.zeros(3)
        std = self._std if self.model.skeleton.parents[joint] >= 0 else self._root_std
        noise = self.rng.standard_normal(particles.shape) * std
        return particles + mu + noise, mu

    def _visible(self, uv: np.ndarray, in_front: np.ndarray) -> np.ndarray:
        return in_front & self.model.camera.in_image(uv)

    def _record_speed(self, new_estimate: np.ndarray) -> None:
        self.velocity = new_estimate - self.estimate
        for j in self.tracked:
            p = self.model.skeleton.parents[j]
            parent_v = self.velocity[p] if p >= 0 else np.zeros(3)
            self.speed[j].update(self.velocity[j], parent_v)
        self.previous = self.estimate
        self.estimate = new_estimate

    def _branch_estimate(
        self,
        joint: int,
        particles: np.ndarray,
        weights: np.ndarray,
        centre: np.ndarray,
        radius: float,
        particle_centres: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Eqn 7 with the robust preset's corrections; returns ``(estimate, particles)``.

        With ``depth_branch``, particles are split by which intersection of their viewing
        ray with the bone sphere they are (near or far side); the lighter side is mirrored
        to the heavier one along its ray, which keeps its pixel (so its likelihood) but stops
        the mean from falling between the two branches. ``particle_centres`` ``(M, 3)`` are
        the sphere centres of the particles when they differ (SPF), else ``centre``.
        """
        cfg = self.config
        if cfg.depth_branch and np.isfinite(radius):
            centres = (
                np.broadcast_to(centre, particles.shape)
                if particle_centres is None
                else particle_centres
            )
            to_cam = particles - self._cam_centre
            side = np.einsum("ij,ij->i", particles - centres, to_cam) >= 0.0  # True: far side
            far_weight = float(weights[side].sum())
            # On a near tie the image cannot choose: stay on the previous estimate's side
            # (hysteresis; following its momentum instead measured worse).
            last = self.estimate[joint]
            prev_far = float(np.dot(last - centre, last - self._cam_centre)) >= 0.0
            keep_far = far_weight > 0.5 if abs(far_weight - 0.5) > BRANCH_TIE else prev_far
            flip = side != keep_far
            if flip.any():
                particles = particles.copy()
                ray = to_cam[flip]
                dist = np.linalg.norm(ray, axis=1)
                direction = ray / dist[:, None]
                other = (
                    2.0 * np.einsum("ij,ij->i", direction, centres[flip] - self._cam_centre) - dist
                )
                particles[flip] = self._cam_centre + direction * other[:, None]
        estimate = weights @ particles
        if cfg.estimate_on_sphere and np.isfinite(radius):
            estimate = sphere_push(estimate, centre, radius)
        return estimate, particles


class JCMMPF(_FilterBase):
    """The joint-chain particle filter: N particles per joint, visited top-down (Eqn 3/13).

    Each child joint's particles are moved by the motion model (Eqn 9), pushed onto the
    sphere around the parent's estimate at this frame (Eqn 10), scored by the rectangle
    histogram (section 3.2), weighted (Eqn 6), averaged (Eqn 7) and resampled when the ESS
    falls under ``resample_threshold * N``.
    """

    def __init__(
        self,
        model: ArmModel,
        config: TrackerConfig,
        *,
        rng: np.random.Generator | int | None = None,
    ):
        super().__init__(model, config, rng=rng)
        n = config.particles
        self.particles = {j: np.repeat(model.start_pose[j][None], n, axis=0) for j in self.tracked}
        self.weights = {j: np.full(n, 1.0 / n) for j in self.tracked}

    def _score(self, bins: np.ndarray, j: int, points: np.ndarray, centre_uv: np.ndarray):
        """Project ``points`` of joint j and score their rectangles from ``centre_uv``, the
        pixel of the parent's estimate (NaN behind the camera; a patch for a root):
        ``(uv, visible, log_lik, rects)``."""
        cam, cfg, model = self.model.camera, self.config, self.model
        uv, in_front = cam.project(points)
        visible = self._visible(uv, in_front)
        if model.skeleton.parents[j] >= 0:
            visible &= bool(cam.in_image(centre_uv))
            ll = model.appearance.log_likelihood(bins, j, centre_uv, uv, visible)
            rects = rect_corners(np.broadcast_to(centre_uv, uv.shape), uv, cfg.arm_height)
        else:
            ll = model.appearance.log_likelihood(bins, j, uv, uv, visible, root=True)
            h = cfg.arm_height
            rects = rect_corners(uv - (h, 0), uv + (h, 0), 2 * h)
        if cfg.child_lookahead > 0 and self.t > 0:
            ll = ll + cfg.child_lookahead * self._lookahead(bins, j, points, uv, visible)
        return uv, visible, ll, rects

    def _lookahead(self, bins, j, points, uv, visible) -> np.ndarray:
        """Evidence from the children: each child's last estimate moved by its last speed,
        put on its sphere around every particle of j, scored from that particle. The best
        child limb starts where its parent's joint is."""
        model = self.model
        total = np.zeros(len(points))
        for c in model.skeleton.children(j):
            guess = self.estimate[c] + self.velocity[c]
            child = sphere_push(
                np.broadcast_to(guess, points.shape), points, float(model.bone_lengths[c])
            )
            cuv, cfront = model.camera.project(child)
            vis = visible & self._visible(cuv, cfront)
            child_ll = model.appearance.log_likelihood(bins, c, uv, cuv, vis)
            total += np.where(np.isfinite(child_ll), child_ll, 0.0)
        return total

    def step(
        self,
        frame: int,
        image: np.ndarray,
        *,
        time: float = 0.0,
        ground_truth: np.ndarray | None = None,
    ) -> FrameEvent:
        model, cfg, cam = self.model, self.config, self.model.camera
        sk = model.skeleton
        bins = model.appearance.frame_bins(image)
        estimate = self.estimate.copy()
        new_velocity = np.zeros_like(estimate)
        steps: dict[int, JointStep] = {}
        for j in sk.order:
            p = sk.parents[j]
            if j not in self.tracked:  # a root held at its start position (Eqn 13)
                steps[j] = self._held_step(j)
                continue
            parent_speed = new_velocity[p] if p >= 0 else np.zeros(3)
            predicted, mu = self._predict(j, self.particles[j], parent_speed)
            centre = estimate[p] if p >= 0 else np.full(3, np.nan)
            # The parent's pixel: its step projected the same estimate.
            centre_uv = steps[p].estimate_px if p >= 0 else _NAN2
            radius = float(model.bone_lengths[j]) if p >= 0 else np.nan
            pushed = sphere_push(predicted, centre, radius, rng=self.rng) if p >= 0 else predicted
            uv, visible, ll, rects = self._score(bins, j, pushed, centre_uv)
            if self.t == 0:  # the start frame: the pose is given, nothing to weigh yet
                weights, ok = np.full(len(ll), 1.0 / len(ll)), True
            else:
                with np.errstate(divide="ignore"):  # a kept weight of 0 is log 0 = -inf
                    prior = np.log(self.weights[j])
                weights, ok = normalise_log_weights(prior + ll)
                for layer in range(cfg.refine_layers if ok else 0):
                    # Annealing-style refinement: resample, jitter less, re-score.
                    idx = systematic_resample(weights, cfg.particles, rng=self.rng)
                    scale = self._std * cfg.refine_shrink ** (layer + 1)
                    jittered = pushed[idx] + self.rng.standard_normal(pushed.shape) * scale
                    pushed = (
                        sphere_push(jittered, centre, radius, rng=self.rng) if p >= 0 else jittered
                    )
                    uv, visible, ll, rects = self._score(bins, j, pushed, centre_uv)
                    weights, ok = normalise_log_weights(ll)
                    if not ok:
                        weights, ok = np.full(len(ll), 1.0 / len(ll)), True
            fallback = not ok
            if self.t == 0:
                est, scored = model.start_pose[j].copy(), pushed
            elif fallback:
                weights = self.weights[j]
                guess = self.estimate[j] + mu
                est = sphere_push(guess, centre, radius) if p >= 0 else guess
                scored = pushed
            else:
                est, scored = self._branch_estimate(j, pushed, weights, centre, radius)
            if not np.all(np.isfinite(est)):
                raise TrackingError(
                    f"the estimate of {sk.joints[j]} became non-finite at frame {frame}"
                )
            ess = effective_sample_size(weights)
            resampled = ess < cfg.resample_threshold * cfg.particles
            if resampled:
                idx = systematic_resample(weights, cfg.particles, rng=self.rng)
                self.particles[j] = scored[idx]
                self.weights[j] = np.full(cfg.particles, 1.0 / cfg.particles)
            else:
                self.particles[j] = scored
                self.weights[j] = weights
            estimate[j] = est
            new_velocity[j] = est - self.estimate[j]
            est_uv = cam.project(est)[0]
            steps[j] = JointStep(
                joint=j,
                name=sk.joints[j],
                parent=p,
                particles_predicted=predicted,
                particles=scored,
                log_likelihoods=ll,
                weights=weights,
                visible=visible,
                projected=uv,
                rects=rects,
                sphere_centre=centre,
                sphere_radius=radius,
                estimate=est,
                estimate_px=est_uv,
                speed=mu,
                ess=ess,
                resampled=bool(resampled),
                fallback=fallback,
            )
        event = _frame_event(frame, time, sk, steps, estimate, ground_truth, cam)
        if self.t > 0:
            self._record_speed(estimate)
        self.t += 1
        return event


class SPF(_FilterBase):
    """The standard particle filter of section 4.3 over the N^K joint combinations.

    Each tracked joint keeps N particles moved by the same motion model. Every combination
    (one particle per joint) is a full pose: its joints are pushed onto the spheres around
    *that combination's* parent positions, top-down, and each child rectangle is drawn from
    that combination's own parent particle. The combination weights give the estimate (Eqn 7
    over combinations), and N combinations are resampled every frame to carry on.

    Unlike JCMMPF, all joints are predicted before any is estimated, so Eqn 12 uses the
    parent's speed of the previous frame; ``child_lookahead`` and ``refine_layers`` are
    JCMMPF's only (the combinations already score every child from its own parent).

    In the events, a joint's ``particles``/``rects`` show its N particles pushed onto the
    sphere around the parent's estimate, and ``weights`` are the marginal weights (summed
    over the other joints' particles); the combination weights are in ``combinations``.
    """

    def __init__(
        self,
        model: ArmModel,
        config: TrackerConfig,
        *,
        rng: np.random.Generator | int | None = None,
    ):
        super().__init__(model, config, rng=rng)
        n, k = config.particles, len(self.tracked)
        if float(n) ** k > config.max_combinations:
            raise TrackingError(
                f"SPF needs {n}^{k} = {n**k} combinations, over the limit of {config.max_combinations}"
            )
        self.particles = {j: np.repeat(model.start_pose[j][None], n, axis=0) for j in self.tracked}
        grids = np.indices((n,) * k).reshape(k, -1).T
        self.combination_index = np.ascontiguousarray(grids)  # (C, K)
        self.axis = {j: a for a, j in enumerate(self.tracked)}

    def step(
        self,
        frame: int,
        image: np.ndarray,
        *,
        time: float = 0.0,
        ground_truth: np.ndarray | None = None,
    ) -> FrameEvent:
        model, cfg, cam = self.model, self.config, self.model.camera
        sk = model.skeleton
        n = cfg.particles
        bins = model.appearance.frame_bins(image)
        idx = self.combination_index
        c = idx.shape[0]
        # Joint positions of every combination, top-down; a joint's positions depend only on
        # its own and its ancestors' indices, so a first-level joint needs only N of them.
        combo_pos: dict[int, np.ndarray] = {}
        combo_centres: dict[int, np.ndarray] = {}
        combo_ll = np.zeros(c)
        predicted: dict[int, np.ndarray] = {}
        mus: dict[int, np.ndarray] = {}
        per_joint_ll: dict[int, np.ndarray] = {}
        per_joint_visible: dict[int, np.ndarray] = {}
        for j in self.tracked:
            p = sk.parents[j]
            parent_speed = self.velocity[p] if p >= 0 else np.zeros(3)
            predicted[j], mus[j] = self._predict(j, self.particles[j], parent_speed)
            mine = predicted[j][idx[:, self.axis[j]]]
            if p >= 0 and p in combo_pos:
                centres = combo_pos[p]
            elif p >= 0:
                centres = np.broadcast_to(self.estimate[p], mine.shape)  # held root
            else:
                centres = None
            if centres is None:
                pos = mine
                uv, front = cam.project(pos)
                vis = self._visible(uv, front)
                ll = model.appearance.log_likelihood(bins, j, uv, uv, vis, root=True)
            elif p in combo_pos:
                pos = sphere_push(mine, centres, float(model.bone_lengths[j]), rng=self.rng)
                uv, front = cam.project(pos)
                cuv, cfront = cam.project(centres)
                vis = self._visible(uv, front) & self._visible(cuv, cfront)
                ll = model.appearance.log_likelihood(bins, j, cuv, uv, vis)
            else:  # parent held: only N distinct positions
                own = sphere_push(
                    predicted[j], self.estimate[p], float(model.bone_lengths[j]), rng=self.rng
                )
                uv_n, front_n = cam.project(own)
                cuv, cfront = cam.project(self.estimate[p])
                vis_n = self._visible(uv_n, front_n) & bool(cfront) & bool(cam.in_image(cuv))
                ll_n = model.appearance.log_likelihood(bins, j, cuv, uv_n, vis_n)
                sel = idx[:, self.axis[j]]
                pos, ll, vis = own[sel], ll_n[sel], vis_n[sel]
            combo_pos[j] = pos
            combo_centres[j] = centres if centres is not None else pos
            combo_ll += ll
            per_joint_ll[j] = ll
            per_joint_visible[j] = vis
        if self.t == 0:
            weights, ok = np.full(c, 1.0 / c), True
        else:
            weights, ok = normalise_log_weights(combo_ll)
        fallback = not ok
        estimate = self.estimate.copy()
        for j in sk.order:
            if j not in self.tracked:
                continue
            p = sk.parents[j]
            radius = float(model.bone_lengths[j]) if p >= 0 else np.nan
            centre = estimate[p] if p >= 0 else np.full(3, np.nan)
            if self.t == 0:
                est = model.start_pose[j].copy()
            elif fallback:
                guess = self.estimate[j] + mus[j]
                est = sphere_push(guess, centre, radius) if p >= 0 else guess
            else:
                est, combo_pos[j] = self._branch_estimate(
                    j, combo_pos[j], weights, centre, radius, np.asarray(combo_centres[j])
                )
            estimate[j] = est
        if not np.all(np.isfinite(estimate)):
            raise TrackingError(f"the estimate became non-finite at frame {frame}")
        ess = effective_sample_size(weights)
        chosen = systematic_resample(weights, n, rng=self.rng)
        steps: dict[int, JointStep] = {}
        for j in sk.order:
            p = sk.parents[j]
            if j not in self.tracked:
                steps[j] = self._held_step(j)
                continue
            a = self.axis[j]
            marginal = np.bincount(idx[:, a], weights=weights, minlength=n)
            ll_max = np.full(n, -np.inf)
            np.maximum.at(ll_max, idx[:, a], per_joint_ll[j])
            radius = float(model.bone_lengths[j]) if p >= 0 else np.nan
            centre = estimate[p] if p >= 0 else np.full(3, np.nan)
            shown = sphere_push(predicted[j], centre, radius) if p >= 0 else predicted[j]
            uv, front = cam.project(shown)
            if p >= 0:
                cuv = cam.project(centre)[0]
                rects = rect_corners(np.broadcast_to(cuv, uv.shape), uv, cfg.arm_height)
            else:
                rects = rect_corners(
                    uv - (cfg.arm_height, 0), uv + (cfg.arm_height, 0), 2 * cfg.arm_height
                )
            vis_any = np.zeros(n, bool)
            np.logical_or.at(vis_any, idx[:, a], per_joint_visible[j])
            steps[j] = JointStep(
                joint=j,
                name=sk.joints[j],
                parent=p,
                particles_predicted=predicted[j],
                particles=shown,
                log_likelihoods=ll_max,
                weights=marginal,
                visible=vis_any,
                projected=uv,
                rects=rects,
                sphere_centre=centre,
                sphere_radius=radius,
                estimate=estimate[j],
                estimate_px=cam.project(estimate[j])[0],
                speed=mus[j],
                ess=ess,
                resampled=True,
                fallback=fallback,
            )
            self.particles[j] = combo_pos[j][chosen]
        combos = CombinationStep(self.tracked, idx, weights, combo_ll)
        event = _frame_event(frame, time, sk, steps, estimate, ground_truth, cam, combos)
        if self.t > 0:
            self._record_speed(estimate)
        self.t += 1
        return event


def _held_step(j: int, sk: Skeleton, position: np.ndarray, position_px: np.ndarray) -> JointStep:
    return JointStep(
        joint=j,
        name=sk.joints[j],
        parent=sk.parents[j],
        particles_predicted=_EMPTY3,
        particles=_EMPTY3,
        log_likelihoods=_EMPTY,
        weights=_EMPTY,
        visible=np.zeros(0, bool),
        projected=_EMPTY2,
        rects=np.zeros((0, 4, 2)),
        sphere_centre=np.full(3, np.nan),
        sphere_radius=float("nan"),
        estimate=position.copy(),
        estimate_px=position_px.copy(),
        speed=np.zeros(3),
        ess=0.0,
        resampled=False,
        fallback=False,
    )


def _frame_event(frame, time, sk, steps, estimate, ground_truth, cam, combos=None) -> FrameEvent:
    gt_px = None
    if ground_truth is not None:
        gt_px = cam.project(np.nan_to_num(ground_truth, nan=0.0))[0]
        gt_px[~np.isfinite(ground_truth).all(axis=1)] = np.nan
    return FrameEvent(
        frame=frame,
        time=time,
        joints=tuple(steps[j] for j in range(len(sk.joints))),
        estimate=estimate,
        # Each joint's step projected its own estimate.
        estimate_px=np.stack([steps[j].estimate_px for j in range(len(sk.joints))]),
        ground_truth=ground_truth,
        ground_truth_px=gt_px,
        combinations=combos,
    )


def make_filter(model: ArmModel, config: TrackerConfig) -> JCMMPF | SPF:
    """The filter ``config.algorithm`` names, seeded by ``config.seed``."""
    return (SPF if config.algorithm == "spf" else JCMMPF)(model, config)


#: Frames :func:`track` decodes ahead of the tracker, in a background thread.
READ_AHEAD = 4


def track(
    clip,
    config: TrackerConfig,
    *,
    start: int = 0,
    stop: int | None = None,
    read_ahead: int = READ_AHEAD,
) -> Iterator[tuple[FrameEvent, np.ndarray]]:
    """Track ``clip`` (a :class:`jcmm_viz.clip.Clip`) over frames ``[start, stop)``.

    Yields ``(event, image)`` per frame, the image being the decoded BGR frame. The appearance
    and bone lengths come from frame 0; the track starts from the ground truth at ``start``.
    The video is decoded ``read_ahead`` frames ahead in a background thread (0: in line);
    the results are the same either way.
    """
    stop = clip.frame_count if stop is None else stop
    frames = clip.frames(start, stop, read_ahead=read_ahead)
    reference = clip.ground_truth_at(0)
    if start == 0:
        first = next(frames, None)
        if first is None:
            return
        ref_image = first[1]
        pending = [first]
    else:
        ref_image = next(clip.frames(0, 1))[1]
        pending = []
    start_pose = clip.ground_truth_at(start)
    if start_pose is None or not np.isfinite(start_pose).all():
        raise TrackingError(f"frame {start} has no complete ground truth to start the track from")
    model = ArmModel.build(clip.camera, clip.skeleton, ref_image, reference, config, start_pose)
    tracker = make_filter(model, config)

    def all_frames():
        yield from pending
        yield from frames

    for index, image in all_frames():
        event = tracker.step(
            index, image, time=index / clip.fps, ground_truth=clip.ground_truth_at(index)
        )
        yield event, image
