"""The parts a filter step is made of, one job each, and :func:`compose`, the one place that
turns a :class:`~jcmm_viz.config.TrackerConfig` into parts.

A step of either filter reads: **predict** (Eqn 9 with the speed model of Eqn 11-12, or for a
tracked root the step its image motion implies, :class:`RootFlow`) ->
**constrain** (Eqn 10) -> **weigh** (Eqn 6 with a :class:`~jcmm_viz.scoring.Likelihood`) ->
[**refine**] -> **estimate** (Eqn 7) -> **resample** (the ESS policy). Every part is chosen at
construction; a variant of a stage is another part, never a flag tested inside the step.

The parts hold no per-frame state: what a joint carries from frame to frame (its particles,
weights and speed history) belongs to the filter. They draw randomness only from the ``rng``
they are handed, in a fixed order, so a run is bit-identical for a seed.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from jcmm_viz.camera import Camera
from jcmm_viz.config import TrackerConfig
from jcmm_viz.cues import from_level, to_level
from jcmm_viz.errors import TrackingError
from jcmm_viz.flow import RegionMotion, region_motion, step_from_motions
from jcmm_viz.motion import (
    LeastSquaresSpeed,
    RidgeSpeed,
    bayes_update,
    effective_sample_size,
    normalise_log_weights,
    sphere_push,
    systematic_resample,
)
from jcmm_viz.scoring import Likelihood, ViewFrame
from jcmm_viz.skeleton import Skeleton

__all__ = [
    "Prediction",
    "RootFlow",
    "RootMotion",
    "SphereConstraint",
    "Unconstrained",
    "BayesWeighting",
    "ChildLookahead",
    "AnnealedRefinement",
    "WeightedMean",
    "DepthBranchMean",
    "OnSphere",
    "FollowImageMotion",
    "RootStepBound",
    "ESSResampling",
    "Parts",
    "compose",
    "tracked_joints",
    "check_combinations",
    "BRANCH_TIE",
]

#: Branch weights closer to one half than this are a tie (see :class:`DepthBranchMean`).
BRANCH_TIE = 0.25


# ----------------------------------------------------------------------------- predict


@dataclass(frozen=True)
class Prediction:
    """Eqn 9: ``x_t = x_{t-1} + v_t``, ``v_t ~ N(mu, sigma I)``; mu comes from the joint's speed
    model (Eqn 11-12, :mod:`jcmm_viz.motion`), ``std = sqrt(sigma)`` per axis (a tracked root
    has its own, ``sqrt(root_sigma)``)."""

    std: float
    root_std: float
    new_speed_model: Callable[[], LeastSquaresSpeed | RidgeSpeed]
    #: The std of a root predicted from its image motion (:class:`RootFlow`) instead.
    flow_std: float = 0.0

    def __call__(
        self,
        particles: np.ndarray,
        mu: np.ndarray,
        *,
        root: bool,
        rng: np.random.Generator,
        flow: bool = False,
    ) -> np.ndarray:
        std = (self.flow_std if flow else self.root_std) if root else self.std
        noise = rng.standard_normal(particles.shape) * std
        return particles + mu + noise


class RootMotion(NamedTuple):
    """What :class:`RootFlow` measured at one frame: the 3D ``step`` ``(3,)`` mm (NaN when
    fewer than :attr:`RootFlow.min_views` views saw the region move) and each view's
    :class:`~jcmm_viz.flow.RegionMotion`, at full-resolution pixels, in view order."""

    step: np.ndarray
    views: tuple[RegionMotion, ...]

    @property
    def found(self) -> bool:
        return bool(np.isfinite(self.step).all())


@dataclass(frozen=True)
class RootFlow:
    """A tracked root's step from the image (not in the paper): how the body's pixels within
    ``radius`` mm of the root's last estimate moved from the last frame to this one in each
    view (the foreground's only where a view has a background model; jcmm_viz.flow), as the
    one 3D step that best explains those motions. The root is then predicted around that step
    (Eqn 9 with it as ``mu``, :attr:`Prediction.flow_std`) instead of around Eqn 11-12's
    extrapolated speed.

    Why: a shoulder has almost no evidence of its own in the rectangles, so the speed model
    only extrapolates where its children's look-ahead pulled it, and at the real footage's
    fast raise it pulled it into the chest. The body's pixels around it say where the torso
    went: followed on its own from frame 0, with no likelihood at all, this step stays 57.5
    mm from the reference's shoulder on average over the 60 frames (127 mm at most), where
    the tracked shoulder was 115 mm off without it (docs/real-footage-experiments.md).

    With fewer than ``min_views`` views seeing the region move, there is no step (the speed
    model predicts as before). One view sees no depth: its step is the least-norm one, across
    its ray."""

    radius: float
    min_views: int = 1
    #: Where a view's foreground leaves the region no tracks, its motion from the tracks that
    #: moved at least this many px (full resolution; 0: none), :func:`jcmm_viz.flow.region_motion`.
    moving_px: float = 0.0

    def __call__(
        self,
        previous: Sequence[ViewFrame],
        current: Sequence[ViewFrame],
        root: np.ndarray,
    ) -> RootMotion:
        """``previous`` and ``current``: every view's frame (:meth:`Likelihood.frames`) at the
        last frame and at this one; ``root`` ``(3,)``, the root's last estimate."""
        # One view after the other: in parallel threads it measured no faster on the real
        # footage (2 cores, already busy decoding and scoring).
        motions = [
            self._view_motion(before, after, root)
            for before, after in zip(previous, current, strict=True)
        ]
        jacobians, shifts = [], []
        for after, motion in zip(current, motions, strict=True):
            if motion.found:
                jacobians.append(after.camera.projection_jacobian(root))
                shifts.append(motion.shift)
        step = step_from_motions(jacobians, shifts) if len(shifts) >= self.min_views else None
        return RootMotion(np.full(3, np.nan) if step is None else step, tuple(motions))

    def _view_motion(self, before: ViewFrame, after: ViewFrame, root: np.ndarray) -> RegionMotion:
        """One view's motion of the region around ``root``, at full-resolution pixels (no
        motion when the root is behind the camera or outside its image)."""
        camera, scale = after.camera, after.scale
        uv, in_front = camera.project(root)
        if not (bool(in_front) and camera.in_image(uv)):
            return RegionMotion.none()
        depth = float(camera.world_to_camera(root)[2])
        radius_px = scale * float(camera.K[0, 0]) * self.radius / depth
        found = region_motion(
            before.level, after.level, to_level(uv, scale), radius_px,
            foreground=before.foreground, moving_px=scale * self.moving_px,
        )  # fmt: skip
        return RegionMotion(
            found.shift / scale, from_level(found.starts, scale), from_level(found.ends, scale)
        )


# ----------------------------------------------------------------------------- constrain


@dataclass(frozen=True)
class SphereConstraint:
    """Eqn 10: each particle moved radially onto the sphere of the bone's length around its
    parent (``centre`` ``(3,)`` or one per particle ``(M, 3)``). A particle at the centre has
    no direction and gets one drawn from ``rng``."""

    def __call__(self, points, centre, radius: float, *, rng=None) -> np.ndarray:
        return sphere_push(points, centre, radius, rng=rng)


@dataclass(frozen=True)
class Unconstrained:
    """A root has no parent, so no sphere: its particles stay where the prediction put them."""

    def __call__(self, points, centre, radius: float, *, rng=None) -> np.ndarray:
        return points


# ----------------------------------------------------------------------------- weigh


@dataclass(frozen=True)
class BayesWeighting:
    """Eqn 6: ``w_t ∝ w_{t-1} P(z_t | x_t)`` with ``P`` from the likelihood; at the start frame
    the pose is given, so every particle weighs the same. Returns ``(weights, ok)``, ``ok``
    False when every particle scored zero (the caller's fallback)."""

    def __call__(
        self, prior: np.ndarray | None, log_likelihoods: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        if prior is None:
            return np.full(len(log_likelihoods), 1.0 / len(log_likelihoods)), True
        return bayes_update(prior, log_likelihoods)

    def uniform_prior(self, log_likelihoods: np.ndarray) -> tuple[np.ndarray, bool]:
        """Eqn 6 right after resampling: the prior is uniform, the weights are the normalised
        likelihoods (SPF resamples every frame)."""
        return normalise_log_weights(log_likelihoods)


@dataclass(frozen=True)
class ChildLookahead:
    """An extra likelihood term (not in the paper): each child's last estimate moved by its
    last speed, put on its sphere around every particle of the joint, and scored from that
    particle, times ``weight``. The best child limb starts where its parent's joint is."""

    weight: float

    def __call__(
        self,
        likelihood: Likelihood,
        observation,
        points: np.ndarray,
        children: tuple[tuple[int, np.ndarray, float], ...],
    ) -> np.ndarray:
        """``children``: ``(joint, guessed position (3,), bone length)`` of each child."""
        total = np.zeros(len(points))
        for child, guess, length in children:
            placed = sphere_push(np.broadcast_to(guess, points.shape), points, length)
            ll = likelihood.score(observation, child, placed, points).log_likelihoods
            total += np.where(np.isfinite(ll), ll, 0.0)
        return self.weight * total


@dataclass(frozen=True)
class AnnealedRefinement:
    """Annealing-style layers after the weighing (not in the paper): per layer, resample,
    jitter by ``std * shrink^layer``, constrain and score again; weights are the new
    likelihoods alone (uniform if all score zero)."""

    layers: int
    shrink: float
    std: float

    def __call__(self, particles, scores, weights, constrain, score, rng):
        """``constrain(points)`` and ``score(points) -> JointScores`` are the joint's own."""
        n = len(particles)
        for layer in range(self.layers):
            idx = systematic_resample(weights, n, rng=rng)
            scale = self.std * self.shrink ** (layer + 1)
            jittered = particles[idx] + rng.standard_normal(particles.shape) * scale
            particles = constrain(jittered)
            scores = score(particles)
            weights, ok = normalise_log_weights(scores.log_likelihoods)
            if not ok:
                weights = np.full(n, 1.0 / n)
        return particles, scores, weights


# ----------------------------------------------------------------------------- estimate


@dataclass(frozen=True)
class WeightedMean:
    """Eqn 7 as written: ``x_hat = sum_i w_i x_i``. Returns ``(estimate, particles)``."""

    def __call__(self, particles, weights, centre, radius, previous, particle_centres=None):
        return weights @ particles, particles


@dataclass(frozen=True)
class DepthBranchMean:
    """Eqn 7 on one depth branch. A viewing ray meets the bone's sphere twice (near and far
    side) and one camera cannot tell the two apart, so the mean of a cloud spread over both
    falls between them. The particles are split by side (``(x - centre) . (x - camera) >= 0``
    is far); the side with more than half the weight is kept, or on a tie (within
    :data:`BRANCH_TIE` of one half) the side of the previous estimate (hysteresis), and the
    other side's particles are mirrored onto it along their rays (same pixel, so the same
    likelihood). Roots (no sphere) get the plain mean."""

    camera_centre: np.ndarray
    tie: float = BRANCH_TIE

    def __call__(self, particles, weights, centre, radius, previous, particle_centres=None):
        if not np.isfinite(radius):
            return weights @ particles, particles
        cam = self.camera_centre
        centres = (
            np.broadcast_to(centre, particles.shape)
            if particle_centres is None
            else particle_centres
        )
        to_cam = particles - cam
        side = np.einsum("ij,ij->i", particles - centres, to_cam) >= 0.0  # True: far side
        far_weight = float(weights[side].sum())
        prev_far = float(np.dot(previous - centre, previous - cam)) >= 0.0
        keep_far = far_weight > 0.5 if abs(far_weight - 0.5) > self.tie else prev_far
        flip = side != keep_far
        if flip.any():
            particles = particles.copy()
            ray = to_cam[flip]
            dist = np.linalg.norm(ray, axis=1)
            direction = ray / dist[:, None]
            other = 2.0 * np.einsum("ij,ij->i", direction, centres[flip] - cam) - dist
            particles[flip] = cam + direction * other[:, None]
        return weights @ particles, particles


@dataclass(frozen=True)
class OnSphere:
    """The ``inner`` estimate put back onto the sphere (a mean of points on a sphere falls
    inside it; Eqn 10 applied to the estimate). Roots are left as they are."""

    inner: WeightedMean | DepthBranchMean

    def __call__(self, particles, weights, centre, radius, previous, particle_centres=None):
        estimate, particles = self.inner(
            particles, weights, centre, radius, previous, particle_centres
        )
        if np.isfinite(radius):
            estimate = sphere_push(estimate, centre, radius)
        return estimate, particles


@dataclass(frozen=True)
class FollowImageMotion:
    """A tracked root whose image motion was measured (:class:`RootFlow` found a step) is
    estimated at its last estimate plus that step, not at its cloud's weighted mean; the
    weights still shape the cloud (which is moved to centre on the estimate) and decide the
    estimate on frames where no view saw the region move. Returns ``(estimate, particles)``.

    Why: a shoulder's own evidence is small beside its children's look-ahead, which wherever
    an upper-arm-long strip of skin reaches the guessed elbow pulls the weighted mean into the
    chest; a share of that pull every frame adds up (docs/real-footage.md). On the real
    footage (four views, N=200, seeds 0-2) the shoulder went from 106.5 to 66.3 mm, the elbow
    from 47.1 to 38.1 and the wrist from 33.8 to 28.8; going only part of the way from the mean
    to the step (nine tenths, three quarters) gave 30.0 / 37.3 mm at the wrist in a first
    version, with 8 frames lost at three quarters. Where the children's evidence is good, as
    on the rendered clips, the look-ahead holds a still root better than its image motion,
    which drifts: the presets follow only a root tracked because it moves
    (:meth:`~jcmm_viz.config.TrackerConfig.for_clip`)."""

    def __call__(
        self, particles: np.ndarray, estimate: np.ndarray, previous: np.ndarray, step: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        followed = previous + step
        return followed, particles + (followed - estimate)


@dataclass(frozen=True)
class RootStepBound:
    """Keeps a tracked root's estimate in the scene: a root has no sphere to hold it, and the
    paper's unbounded Eqn 12 fit ran it off to 1e50 mm. An estimate that moved more than
    ``max_step`` mm from the previous one, or left what every camera sees (less than
    MIN_DEPTH_MM in front of it, or its pixel outside the image), or is not finite, is not
    plausible: the previous estimate is kept (so the speed model records no motion and stops
    feeding on its own extrapolation) and the cloud is moved with it (:meth:`recentre`).
    Returns ``(estimate, bounded)``.

    With a ``stride`` (``root_max_step``; a root tracked because it moves gets
    ``moving_root_max_step``), a longer step is first shortened to that length along its
    direction: the estimate goes towards the evidence, no faster; the cloud stays where the
    evidence put it and ``bounded`` stays False. A torso does not jump: on the real footage a
    shoulder's reference moves about 10 mm a frame, and a 30 mm stride keeps the estimate
    from following a cloud that slides into the chest at the fast raise (no frame lost over
    nine seeds, against 5 and 7 of 177 without; docs/real-footage-experiments.md)."""

    max_step: float
    camera: Camera
    other_cameras: tuple[Camera, ...] = ()
    stride: float = 0.0

    def __call__(self, estimate: np.ndarray, previous: np.ndarray) -> tuple[np.ndarray, bool]:
        step = estimate - previous
        if self.stride > 0 and np.isfinite(step).all():
            length = float(np.sqrt(step @ step))
            if length > self.stride:
                step = step * (self.stride / length)
                estimate = previous + step
        plausible = bool(np.isfinite(step).all()) and float(np.sqrt(step @ step)) <= self.max_step
        if plausible:
            plausible = any(self._sees(cam, estimate) for cam in (self.camera, *self.other_cameras))
        return (estimate, False) if plausible else (previous.copy(), True)

    @staticmethod
    def _sees(camera: Camera, point: np.ndarray) -> bool:
        uv, in_front = camera.project(point)
        return bool(in_front) and bool(camera.in_image(uv))

    @staticmethod
    def recentre(particles: np.ndarray, unbounded: np.ndarray, held: np.ndarray) -> np.ndarray:
        """The particles moved by ``held - unbounded`` (all at ``held`` if that is not finite)."""
        shift = held - unbounded
        if not np.isfinite(shift).all():
            return np.broadcast_to(held, particles.shape).copy()
        moved = particles + shift
        return moved if np.isfinite(moved).all() else np.broadcast_to(held, particles.shape).copy()


# ----------------------------------------------------------------------------- resample


@dataclass(frozen=True)
class ESSResampling:
    """Systematic resampling when the effective sample size ``1 / sum w^2`` falls under
    ``threshold * N`` (weights then uniform). Returns ``(particles, weights, ess, resampled)``."""

    threshold: float

    def __call__(self, particles, weights, rng):
        ess = effective_sample_size(weights)
        n = len(weights)
        if ess < self.threshold * n:
            idx = systematic_resample(weights, n, rng=rng)
            return particles[idx], np.full(n, 1.0 / n), ess, True
        return particles, weights, ess, False


# ----------------------------------------------------------------------------- compose


@dataclass(frozen=True)
class Parts:
    """The parts of one filter, chosen by :func:`compose`."""

    predict: Prediction
    root_flow: RootFlow | None
    constrain: SphereConstraint
    constrain_root: Unconstrained
    likelihood: Likelihood
    weigh: BayesWeighting
    lookahead: ChildLookahead | None
    refine: AnnealedRefinement | None
    estimate: WeightedMean | DepthBranchMean | OnSphere
    follow_root: FollowImageMotion | None
    bound_root: RootStepBound
    resample: ESSResampling

    def describe(self) -> dict[str, str]:
        """Stage -> the part's repr: what a configuration composes (docs/architecture.md)."""
        return {name: repr(getattr(self, name)) for name in self.__dataclass_fields__}


def compose(
    config: TrackerConfig, camera: Camera | Sequence[Camera], likelihood: Likelihood
) -> Parts:
    """The parts ``config`` names: the only place that reads the behaviour knobs.

    ``camera``: the clip's camera, or every view's in view order. With several views depth is
    seen, so there is no depth branch to keep: the robust estimator is the mean put back on
    the sphere (mirroring particles along one view's rays would move them in the others), and
    the children's look-ahead weighs ``multi_view_lookahead`` instead of ``child_lookahead``."""
    cameras = (camera,) if isinstance(camera, Camera) else tuple(camera)
    # With several views the children's limbs pin down their parent (measured: 3 views, elbow
    # 26.7 -> 17.8 mm on a rendered frontal clip at weight 1; weight 2 brought the 2-view CMU
    # punch under 30 mm, docs/benchmarks.md); with one it measured no gain for 17% more time.
    lookahead = config.child_lookahead if len(cameras) == 1 else config.multi_view_lookahead
    std = float(np.sqrt(config.sigma))
    if config.speed_model == "lsq":
        new_speed_model = functools.partial(LeastSquaresSpeed, config.speed_window)
    else:
        new_speed_model = functools.partial(
            RidgeSpeed, config.speed_window, config.ridge, config.max_speed
        )

    estimate: WeightedMean | DepthBranchMean | OnSphere = (
        DepthBranchMean(cameras[0].centre_world)
        if config.depth_branch and len(cameras) == 1
        else WeightedMean()
    )
    if config.estimate_on_sphere:
        estimate = OnSphere(estimate)
    return Parts(
        predict=Prediction(
            std,
            float(np.sqrt(config.root_sigma)),
            new_speed_model,
            float(np.sqrt(config.root_flow_sigma)),
        ),  # fmt: skip
        root_flow=(
            RootFlow(config.root_flow_radius, moving_px=config.root_flow_moving_px)
            if config.root_flow and config.track_root
            else None
        ),
        constrain=SphereConstraint(),
        constrain_root=Unconstrained(),
        likelihood=likelihood,
        weigh=BayesWeighting(),
        lookahead=ChildLookahead(lookahead) if lookahead > 0 else None,
        refine=(
            AnnealedRefinement(config.refine_layers, config.refine_shrink, std)
            if config.refine_layers > 0
            else None
        ),
        estimate=estimate,
        follow_root=(
            FollowImageMotion()
            if config.root_follow_flow and config.root_flow and config.track_root
            else None
        ),
        bound_root=RootStepBound(
            config.root_step_bound, cameras[0], cameras[1:], stride=config.root_max_step
        ),
        resample=ESSResampling(config.resample_threshold),
    )


def tracked_joints(skeleton: Skeleton, track_root: bool) -> tuple[int, ...]:
    """The joints a filter samples, top-down: every child joint, and the roots when
    ``track_root`` (else they are held at their start position, Eqn 13)."""
    return tuple(j for j in skeleton.order if skeleton.parents[j] != -1 or track_root)


def check_combinations(skeleton: Skeleton, config: TrackerConfig) -> int:
    """The number of SPF combinations N^K of ``config`` on ``skeleton``; raises
    :class:`TrackingError` when it is over ``config.max_combinations``."""
    k = len(tracked_joints(skeleton, config.track_root))
    n = config.particles
    if float(n) ** k > config.max_combinations:
        raise TrackingError(
            f"SPF needs {n}^{k} = {n**k} combinations, over the limit of "
            f"{config.max_combinations}; use fewer particles"
        )
    return n**k
