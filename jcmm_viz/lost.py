"""Lost frames, found without ground truth: an observer that judges each joint at each frame.

:class:`LostDetector` is fed the :class:`~jcmm_viz.events.FrameEvent` stream (it is a pipeline
observer, and :func:`jcmm_viz.pipeline.run` feeds one to every run) and marks a joint **lost**
at a frame when one of these rules fires, in this order (every rule that fires is a reason):

``fallback``
    every particle scored zero (``JointStep.fallback``): the estimate is the motion prediction.
``likelihood``
    the best particle's log-likelihood fell far below what the start frame scored: the
    reference ``ref`` is the best log-likelihood of the joint's particles in the first event
    (the start frame, whose particles are spread about the given pose, so its best particle
    is about the frame-0 appearance's own rectangle; it has no children's look-ahead, which
    later frames add: judged on their own score the real footage's good shoulder and elbow
    frames were flagged far more often, docs/events.md), and the rule fires when
    ``ref - best > LIKELIHOOD_DROP * max(|ref|, likelihood_lambda)``. The scale makes one
    threshold serve both scores: the log-odds score is a sum of evidence (``ref`` > 0, about
    4.7 for the rendered elbows), so a drop of 60% of ``ref`` is most of the frame-0 evidence
    gone; the Bhattacharyya score ``-lambda (1 - BC)`` has ``ref`` about 0 and its range is
    lambda, so 60% of lambda is ``BC`` fallen by 0.6.
``ess``
    the effective sample size collapsed: ``ess < ESS_COLLAPSE`` effective particles (out of N
    for JCMMPF, out of the N^K combinations for SPF): the weight is on one or two particles.
``bounded``
    a tracked root's estimate was held in place (``JointStep.bounded``): it would have left
    the scene or moved further than ``root_step_bound``.
``speed``
    the estimate moved more than ``MAX_STEP_MM`` from the previous frame's.
``bone``
    a child's estimate is off its bone sphere: ``| |estimate - parent estimate| - radius | >
    BONE_TOLERANCE * radius``. With the robust preset's ``estimate_on_sphere`` the estimate is
    put back on the sphere, so this never fires there; with the paper's plain weighted mean a
    cloud spread over the sphere pulls its mean inside it.
``fold``
    the joint below an elbow (a joint whose parent's name ends in ``elbow``, and that parent
    has a parent) makes the elbow bend further than an elbow bends: the angle at the elbow
    between the two bones' estimates is under ``180 - MAX_ELBOW_FLEXION`` degrees. Such a
    forearm lies folded onto its upper arm, where in every view it finds the same skin.

The start frame (the first event) is never lost: its pose is given. A held root (a joint with
0 particles) is never lost either: it is not estimated. The detector reads the events'
particles, scores, weights, flags and estimates, and never ``ground_truth``: the error against
the ground truth, where the clip has it, is reported beside the verdict, not used by it.

How the thresholds were chosen: ``python benchmarks/lost_detector.py`` renders the frontal
clips seeds 1-6 (100 frames) and tracks them and ``recordings/sample.avi`` with both presets
at N = 100, and counts the frames flagged against the frames whose 3D error is over
``metrics.LOST_THRESHOLD_MM`` (100 mm). Each threshold sits past what good frames (error
under 100 mm) reached on those runs (the constants below say by how much); the counts, and
what the detector cannot see (a depth error with a perfect 2D fit), are in docs/events.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from jcmm_viz.events import FrameEvent

__all__ = [
    "LIKELIHOOD_DROP",
    "ESS_COLLAPSE",
    "MAX_STEP_MM",
    "BONE_TOLERANCE",
    "MAX_ELBOW_FLEXION",
    "REASONS",
    "JointVerdict",
    "FrameVerdict",
    "JointLost",
    "LostDetector",
    "format_lost_lines",
    "format_lost_markdown",
    "frame_ranges",
]

#: The ``likelihood`` rule: the best particle lost more than this fraction of the reference's
#: scale (``max(|ref|, likelihood_lambda)``). On the measured runs good frames (3D error under
#: 100 mm) lost at most 0.55 (robust), 0.64 (paper) and 0.73 (a tracked root); a frame that
#: shows no arm (a black video) loses 1.0 or more with either score.
LIKELIHOOD_DROP = 0.6
#: The ``ess`` rule: fewer effective particles than this. On the measured runs good frames
#: went down to 4.5 (JCMMPF, N = 100; once 1.3 with the paper preset tracking the root) and to
#: 47 of SPF's 400 combinations (N = 20).
ESS_COLLAPSE = 2.0
#: The ``speed`` rule, mm per frame: 150 mm/frame is 3.75 m/s at 25 fps, almost three times
#: the fastest rendered wrist (1.35 m/s, 54 mm/frame); the robust preset's largest step on a
#: good frame was 81 mm, while the paper preset's estimates, once off the arm, jump by about
#: 500 mm per frame (the median over its frames with an error over 100 mm).
MAX_STEP_MM = 150.0
#: The ``bone`` rule, a fraction of the bone length (1% is about 3 mm on the rendered arms).
#: The paper preset's weighted mean sat at most 1.2 mm off the sphere on good frames.
BONE_TOLERANCE = 0.01
#: The ``fold`` rule, degrees: an elbow flexes to about 150 at the most (the forearm then 30
#: degrees from the upper arm). The real captures and the rendered motions bend much less:
#: the two CMU captures to 53 and 58 degrees between the bones, the real footage's reference
#: to 52, the rendered motions to 55 (ten seeds of each); the tracker's estimates on the real
#: footage to 68 over frames 0-59, and to 7-38 once its wrist is lost past frame 75.
MAX_ELBOW_FLEXION = 150.0

#: Every reason, in the order the rules are checked (and joined in ``JointVerdict.reason``).
REASONS = ("fallback", "likelihood", "ess", "bounded", "speed", "bone", "fold")


@dataclass(frozen=True)
class JointVerdict:
    """One joint at one frame: the reasons it is lost (empty: not lost)."""

    joint: int
    name: str
    reasons: tuple[str, ...] = ()

    @property
    def lost(self) -> bool:
        return bool(self.reasons)

    @property
    def reason(self) -> str:
        """The reasons joined with ``+`` (e.g. ``likelihood+speed``); ``""`` when not lost."""
        return "+".join(self.reasons)


@dataclass(frozen=True)
class FrameVerdict:
    """The detector's verdict on one frame: one :class:`JointVerdict` per joint, in skeleton
    order."""

    frame: int
    joints: tuple[JointVerdict, ...]

    @property
    def any_lost(self) -> bool:
        return any(v.lost for v in self.joints)

    @property
    def lost_joints(self) -> tuple[JointVerdict, ...]:
        return tuple(v for v in self.joints if v.lost)


@dataclass(frozen=True)
class JointLost:
    """A joint's lost frames over a run (:meth:`LostDetector.summary`)."""

    name: str
    held: bool  # a held root: never estimated, never lost
    frames: int  # frames judged (every frame after the start)
    lost_frames: tuple[int, ...]
    reasons: dict[str, int]  # reason -> frames it fired on
    median_ess: float  # over the judged frames; NaN for a held root or no frame

    @property
    def first_lost(self) -> int | None:
        return self.lost_frames[0] if self.lost_frames else None

    def as_dict(self) -> dict:
        return {
            "lost_frames": list(self.lost_frames),
            "first_lost": self.first_lost,
            "lost_reasons": dict(self.reasons),
            "median_ess": None if math.isnan(self.median_ess) else self.median_ess,
        }


@dataclass
class _Joint:
    """What the detector keeps per joint: the reference and a few numbers per frame."""

    name: str
    held: bool
    reference: float = -math.inf  # best log-likelihood at the start frame
    previous: np.ndarray | None = None  # the previous frame's estimate
    lost_frames: list[int] = field(default_factory=list)
    reasons: dict[str, int] = field(default_factory=dict)
    ess: list[float] = field(default_factory=list)


class LostDetector:
    """Mark joints lost frame by frame, from the events alone (see the module docstring).

    ``detector(event, image=None)`` returns the frame's :class:`FrameVerdict` and keeps the
    lost frames; calling it again with the same event returns the same verdict without
    counting it twice, so several observers can share one detector (``pipeline.run(...,
    lost=detector)`` feeds it first). ``config`` (a :class:`~jcmm_viz.config.TrackerConfig`)
    gives ``likelihood_lambda``, the scale of the Bhattacharyya score; the thresholds default
    to the module's constants.
    """

    def __init__(
        self,
        config=None,
        *,
        likelihood_drop: float = LIKELIHOOD_DROP,
        ess_collapse: float = ESS_COLLAPSE,
        max_step_mm: float = MAX_STEP_MM,
        bone_tolerance: float = BONE_TOLERANCE,
        max_elbow_flexion: float = MAX_ELBOW_FLEXION,
    ) -> None:
        self.likelihood_lambda = float(config.likelihood_lambda) if config is not None else 0.0
        self.likelihood_drop = float(likelihood_drop)
        self.ess_collapse = float(ess_collapse)
        self.max_step_mm = float(max_step_mm)
        self.bone_tolerance = float(bone_tolerance)
        self.max_elbow_flexion = float(max_elbow_flexion)
        self.start_frame: int | None = None
        self.frames = 0  # events seen, the start frame included
        self._joints: list[_Joint] | None = None
        self._last: tuple[FrameEvent, FrameVerdict] | None = None

    # -- per frame ---------------------------------------------------------------------------
    def __call__(self, event: FrameEvent, image=None) -> FrameVerdict:
        if self._last is not None and self._last[0] is event:
            return self._last[1]
        if self._joints is None:
            verdict = self._start(event)
        else:
            verdict = self._judge(event)
        self.frames += 1
        self._last = (event, verdict)
        return verdict

    judge = __call__

    def _start(self, event: FrameEvent) -> FrameVerdict:
        """The first event: the given pose. Keep each joint's reference score."""
        self.start_frame = event.frame
        self._joints = []
        for step in event.joints:
            j = _Joint(step.name, held=step.n_particles == 0)
            finite = step.log_likelihoods[np.isfinite(step.log_likelihoods)]
            if finite.size:
                j.reference = float(finite.max())
            j.previous = np.array(step.estimate, dtype=np.float64)
            self._joints.append(j)
        return FrameVerdict(event.frame, tuple(JointVerdict(s.joint, s.name) for s in event.joints))

    def _judge(self, event: FrameEvent) -> FrameVerdict:
        verdicts = []
        for step, j in zip(event.joints, self._joints, strict=True):
            reasons = ()
            if not j.held:
                reasons = self.reasons(step, j) + (("fold",) if self.folded(event, step) else ())
                j.ess.append(float(step.ess))
            if reasons:
                j.lost_frames.append(event.frame)
                for r in reasons:
                    j.reasons[r] = j.reasons.get(r, 0) + 1
            j.previous = np.array(step.estimate, dtype=np.float64)
            verdicts.append(JointVerdict(step.joint, step.name, reasons))
        return FrameVerdict(event.frame, tuple(verdicts))

    def reasons(self, step, joint: _Joint) -> tuple[str, ...]:
        """The rules that fire for ``step`` (a tracked joint after the start frame)."""
        out = []
        if step.fallback:
            out.append("fallback")
        elif math.isfinite(joint.reference):
            finite = step.log_likelihoods[np.isfinite(step.log_likelihoods)]
            best = float(finite.max()) if finite.size else -math.inf
            scale = max(abs(joint.reference), self.likelihood_lambda)
            if scale > 0 and joint.reference - best > self.likelihood_drop * scale:
                out.append("likelihood")
        if step.ess < self.ess_collapse:
            out.append("ess")
        if step.bounded:
            out.append("bounded")
        if joint.previous is not None:
            moved = float(np.linalg.norm(np.asarray(step.estimate) - joint.previous))
            if not moved <= self.max_step_mm:  # NaN counts as implausible
                out.append("speed")
        radius = step.sphere_radius
        if step.parent >= 0 and math.isfinite(radius):
            bone = float(np.linalg.norm(np.asarray(step.estimate) - step.sphere_centre))
            if not abs(bone - radius) <= self.bone_tolerance * radius:
                out.append("bone")
        return tuple(out)

    def folded(self, event: FrameEvent, step) -> bool:
        """Whether ``step``'s joint, below an elbow (see the module docstring), bends that
        elbow past ``max_elbow_flexion`` at ``event``'s estimates."""
        elbow = step.parent
        if elbow < 0 or not event.joints[elbow].name.endswith("elbow"):
            return False
        shoulder = event.joints[elbow].parent
        if shoulder < 0:
            return False
        at = np.asarray(event.estimate[elbow], dtype=np.float64)
        up = np.asarray(event.estimate[shoulder], dtype=np.float64) - at
        down = np.asarray(step.estimate, dtype=np.float64) - at
        lengths = float(np.linalg.norm(up) * np.linalg.norm(down))
        if not (np.isfinite(lengths) and lengths > 0):
            return False  # an estimate at its parent's or not finite: the speed or bone rules
        cosine = float(np.clip(up @ down / lengths, -1.0, 1.0))
        return math.degrees(math.acos(cosine)) < 180.0 - self.max_elbow_flexion

    # -- the run -----------------------------------------------------------------------------
    @property
    def any_lost(self) -> bool:
        return any(j.lost_frames for j in self._joints or ())

    @property
    def lost_frames(self) -> dict[str, list[int]]:
        """Joint name -> the frames it was lost on, in order."""
        return {j.name: list(j.lost_frames) for j in self._joints or ()}

    def summary(self) -> dict[str, JointLost]:
        """Per joint (skeleton order): its lost frames, the first, the reasons, the median
        ESS. Empty before the first event."""
        judged = max(0, self.frames - 1)
        out = {}
        for j in self._joints or ():
            out[j.name] = JointLost(
                name=j.name,
                held=j.held,
                frames=judged,
                lost_frames=tuple(j.lost_frames),
                reasons={r: j.reasons[r] for r in REASONS if r in j.reasons},
                median_ess=float(np.median(j.ess)) if j.ess else math.nan,
            )
        return out

    def thresholds(self) -> dict[str, float]:
        """The thresholds this detector uses (for the metrics JSON and the summary)."""
        return {
            "likelihood_drop": self.likelihood_drop,
            "likelihood_lambda": self.likelihood_lambda,
            "ess_collapse": self.ess_collapse,
            "max_step_mm": self.max_step_mm,
            "bone_tolerance": self.bone_tolerance,
            "max_elbow_flexion": self.max_elbow_flexion,
        }


def format_lost_lines(summary: dict[str, JointLost]) -> list[str]:
    """Plain-text lines, one per joint: lost frames, the first, the reasons, the median ESS."""
    lines = []
    for name, s in summary.items():
        if s.held:
            lines.append(f"{name:<16} held (not estimated)")
            continue
        count = len(s.lost_frames)
        text = f"{count:4d} of {s.frames} frames lost"
        if count:
            why = ", ".join(f"{r} {n}" for r, n in s.reasons.items())
            text += f", first at {s.first_lost} ({why})"
        ess = "" if math.isnan(s.median_ess) else f"; median ESS {s.median_ess:.1f}"
        lines.append(f"{name:<16} {text}{ess}")  # no ESS: no frame after the start
    return lines


def frame_ranges(frames, limit: int = 12) -> str:
    """``[3, 4, 5, 9]`` -> ``"3-5, 9"``; after ``limit`` ranges, ``", ..."``."""
    ranges: list[list[int]] = []
    for f in frames:
        if ranges and f == ranges[-1][1] + 1:
            ranges[-1][1] = f
        else:
            ranges.append([f, f])
    text = [f"{a}" if a == b else f"{a}-{b}" for a, b in ranges[:limit]]
    return ", ".join(text + (["..."] if len(ranges) > limit else []))


def format_lost_markdown(summary: dict[str, JointLost]) -> list[str]:
    """The lines of a markdown table: per joint the frames lost (how many, which, the first),
    the reasons and the median ESS."""
    from jcmm_viz.metrics import markdown_table

    header = ["joint", "lost", "first", "frames", "reasons", "median ESS"]
    rows = []
    for name, s in summary.items():
        if s.held:
            rows.append([name, "held", "", "", "", ""])
            continue
        ess = "–" if math.isnan(s.median_ess) else f"{s.median_ess:.1f}"
        rows.append(
            [
                name,
                f"{len(s.lost_frames)} of {s.frames}",
                "–" if s.first_lost is None else str(s.first_lost),
                frame_ranges(s.lost_frames) or "–",
                ", ".join(f"{r} {n}" for r, n in s.reasons.items()) or "–",
                ess,
            ]
        )
    if not rows:
        rows = [["(no frames)", "", "", "", "", ""]]
    return markdown_table(header, rows, numbers_from=None)
