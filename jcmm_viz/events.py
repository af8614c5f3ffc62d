"""The event stream: one plain-data record per video frame, what the tracker saw and did.

Events are frozen dataclasses holding numpy arrays; nothing here knows about Rerun or the CLI.
Their arrays are made read-only when the event is built (they are shared with the tracker's
state of that frame): an observer that writes into one gets a ``ValueError``, never a
corrupted next frame. Shapes use N for the particles of a joint and C for SPF combinations.
See docs/events.md.
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

__all__ = ["JointStep", "FrameEvent", "CombinationStep"]


def _freeze(obj) -> None:
    """Every numpy array field of the dataclass ``obj`` made read-only, for good: the array is
    frozen and the event holds a view of it, and numpy refuses to make a view of a read-only
    array writeable again (``flags.writeable = True`` raises)."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, np.ndarray):
            object.__setattr__(obj, f.name, _frozen(value))
        elif isinstance(value, Mapping):  # name -> array: a read-only mapping of frozen arrays
            frozen = {k: _frozen(v) if isinstance(v, np.ndarray) else v for k, v in value.items()}
            object.__setattr__(obj, f.name, types.MappingProxyType(frozen))


def _frozen(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array.view()


@dataclass(frozen=True, eq=False)
class JointStep:
    """One joint's update at one frame.

    For a root held at its frame-0 position (the paper's Eqn 13 case) the particle arrays have
    N = 0 rows and ``sphere_radius`` is NaN.

    Attributes:
        joint: index in the skeleton; ``name`` its name; ``parent`` its parent's index or -1.
        particles_predicted: (N, 3) mm, after the motion model (Eqn 9), before the sphere push.
        particles: (N, 3) mm, after the sphere push (Eqn 10): the particles that were scored.
        log_likelihoods: (N,) log P(z | x) of each particle (-inf where it scored zero).
        weights: (N,) normalised weights after Eqn 6 (sum to 1).
        visible: (N,) bool, the particle and its parent projected inside the image, in front.
        projected: (N, 2) pixel of each particle (NaN behind the camera).
        rects: (N, 4, 2) corners of each scored rectangle in pixels, parent end first.
        sphere_centre: (3,) the parent's estimate at this frame (NaN for a root).
        sphere_radius: bone length from frame 0 in mm (NaN for a root).
        estimate: (3,) Eqn 7 estimate (after the preset's post-processing, see docs/tracker.md).
        estimate_px: (2,) its projection.
        speed: (3,) mm/frame, the mean mu of the motion model used at this frame: Eqn 11/12's,
            or for a root predicted from its image motion (``root_flow``) the step it gave.
        ess: effective sample size of ``weights`` (before resampling).
        resampled: whether the particles were resampled after this frame.
        fallback: whether every particle scored zero and the fallback fired (weights kept
            from the previous frame, estimate = the motion prediction).
        bounded: whether a tracked root's estimate was held in the scene this frame (it
            would have moved further than ``root_step_bound`` or behind the camera).
        log_likelihood_components: name -> (N,) the parts of ``log_likelihoods`` (a cue's,
            ``C1/colour`` per view with several, ``lookahead``): where a particle scored they
            sum to its log-likelihood (up to float rounding), elsewhere they are 0; a
            read-only mapping of read-only arrays, empty for a held root.
        image_motion: view index -> (M, 2, 2) px, the tracks ``[start, end]`` (last frame's
            pixel, this frame's; full resolution) that gave a root's image-motion step, one
            entry per view that saw its region move; empty when ``speed`` is Eqn 11/12's.
    """

    joint: int
    name: str
    parent: int
    particles_predicted: np.ndarray
    particles: np.ndarray
    log_likelihoods: np.ndarray
    weights: np.ndarray
    visible: np.ndarray
    projected: np.ndarray
    rects: np.ndarray
    sphere_centre: np.ndarray
    sphere_radius: float
    estimate: np.ndarray
    estimate_px: np.ndarray
    speed: np.ndarray
    ess: float
    resampled: bool
    fallback: bool
    bounded: bool = False
    log_likelihood_components: Mapping[str, np.ndarray] = field(default_factory=dict)
    image_motion: Mapping[int, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _freeze(self)

    @property
    def predicted_from_image(self) -> bool:
        """Whether ``speed`` is the root's image-motion step (``image_motion``)."""
        return bool(self.image_motion)

    @property
    def n_particles(self) -> int:
        return int(self.particles.shape[0])


@dataclass(frozen=True, eq=False)
class CombinationStep:
    """SPF only: the joint weights of the N^K particle combinations.

    Attributes:
        joints: indices of the sampled joints, the axes of a combination.
        indices: (C, len(joints)) particle index of each joint in each combination.
        weights: (C,) normalised combination weights.
        log_likelihoods: (C,) summed log-likelihood of each combination.
    """

    joints: tuple[int, ...]
    indices: np.ndarray
    weights: np.ndarray
    log_likelihoods: np.ndarray

    def __post_init__(self) -> None:
        _freeze(self)


@dataclass(frozen=True, eq=False)
class FrameEvent:
    """Everything the tracker did at one video frame.

    Attributes:
        frame: 0-based video frame index; ``time`` = frame / fps in seconds.
        joints: one :class:`JointStep` per skeleton joint, in skeleton order.
        estimate: (K, 3) mm, the estimated pose.
        estimate_px: (K, 2) its projection.
        combinations: SPF's combination weights, None for JCMMPF.
        ground_truth: (K, 3) mm with NaN where unknown, or None when the frame has none.
        ground_truth_px: (K, 2) its projection (NaN where unknown), or None.

    A filter never sees ground truth: its events have None there, and the driver
    (:func:`jcmm_viz.pipeline.track`) attaches the clip's with :meth:`with_ground_truth`.
    """

    frame: int
    time: float
    joints: tuple[JointStep, ...]
    estimate: np.ndarray
    estimate_px: np.ndarray
    combinations: CombinationStep | None = None
    ground_truth: np.ndarray | None = None
    ground_truth_px: np.ndarray | None = None

    def __post_init__(self) -> None:
        _freeze(self)

    def with_ground_truth(
        self, ground_truth: np.ndarray | None, ground_truth_px: np.ndarray | None
    ) -> FrameEvent:
        """This event with the clip's ground truth of the frame beside the estimate."""
        return dataclasses.replace(self, ground_truth=ground_truth, ground_truth_px=ground_truth_px)

    @property
    def any_fallback(self) -> bool:
        return any(step.fallback for step in self.joints)

    @property
    def any_bounded(self) -> bool:
        return any(step.bounded for step in self.joints)
