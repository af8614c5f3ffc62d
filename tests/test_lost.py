"""The lost-frame detector (jcmm_viz.lost): each rule on hand-made events, then on a clip
whose video goes black, and never reading the ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jcmm_viz.clip import load_clip
from jcmm_viz.config import preset
from jcmm_viz.events import FrameEvent, JointStep
from jcmm_viz.lost import (
    BONE_TOLERANCE,
    ESS_COLLAPSE,
    LIKELIHOOD_DROP,
    MAX_STEP_MM,
    LostDetector,
)
from jcmm_viz.pipeline import run

N = 4
SHOULDER = np.array([0.0, 0.0, 1000.0])
RADIUS = 300.0


def step(
    joint: int,
    estimate,
    *,
    ll=(1.0, 2.0, 3.0, 4.0),
    weights=(0.25, 0.25, 0.25, 0.25),
    ess: float = 4.0,
    fallback: bool = False,
    bounded: bool = False,
    held: bool = False,
    centre=SHOULDER,
) -> JointStep:
    """A joint's step: joint 0 a root (held: 0 particles), 1 its child on a 300 mm sphere."""
    n = 0 if held else N
    estimate = np.asarray(estimate, dtype=np.float64)
    return JointStep(
        joint=joint,
        name=["shoulder", "elbow"][joint],
        parent=-1 if joint == 0 else 0,
        particles_predicted=np.tile(estimate, (n, 1)),
        particles=np.tile(estimate, (n, 1)),
        log_likelihoods=np.array(ll if n else (), dtype=np.float64),
        weights=np.array(weights if n else (), dtype=np.float64),
        visible=np.ones(n, bool),
        projected=np.zeros((n, 2)),
        rects=np.zeros((n, 4, 2)),
        sphere_centre=np.full(3, np.nan) if joint == 0 else np.asarray(centre, np.float64),
        sphere_radius=math.nan if joint == 0 else RADIUS,
        estimate=estimate,
        estimate_px=np.zeros(2),
        speed=np.zeros(3),
        ess=0.0 if held else ess,
        resampled=False,
        fallback=fallback,
        bounded=bounded,
    )


ELBOW = SHOULDER + [0.0, 0.0, -RADIUS]  # on the sphere


def event(frame: int, shoulder: JointStep, elbow: JointStep, gt=None) -> FrameEvent:
    return FrameEvent(
        frame=frame,
        time=frame / 25.0,
        joints=(shoulder, elbow),
        estimate=np.stack([shoulder.estimate, elbow.estimate]),
        estimate_px=np.zeros((2, 2)),
        ground_truth=gt,
        ground_truth_px=None if gt is None else np.zeros((2, 2)),
    )


def held(frame: int = 0) -> JointStep:
    return step(0, SHOULDER, held=True)


def judge(second: JointStep, first: JointStep | None = None, config=None, shoulder=None):
    """The elbow's reasons at frame 1, after a start frame with the best log-likelihood 4."""
    detector = LostDetector(config)
    detector(event(0, shoulder or held(), first or step(1, ELBOW)))
    verdict = detector(event(1, shoulder or held(), second))
    return verdict.joints[1].reasons, detector


def test_a_good_frame_is_not_lost_and_the_start_frame_never_is():
    detector = LostDetector()
    start = detector(event(0, held(), step(1, ELBOW, ll=(-np.inf,) * 4, ess=0.5)))
    assert not start.any_lost  # the start frame: the pose is given
    verdict = detector(event(1, held(), step(1, ELBOW, ll=(1.0, 2.0, 3.0, 3.9))))
    assert verdict.frame == 1 and not verdict.any_lost
    assert [v.reason for v in verdict.joints] == ["", ""]


def test_likelihood_rule_at_the_threshold():
    # reference 4 (the start frame's best), scale max(|4|, lambda 0) = 4: lost below 4 - 0.6 * 4
    limit = 4.0 - LIKELIHOOD_DROP * 4.0
    assert judge(step(1, ELBOW, ll=(0.0, 0.0, 0.0, limit)))[0] == ()
    assert judge(step(1, ELBOW, ll=(0.0, 0.0, 0.0, limit - 1e-9)))[0] == ("likelihood",)
    # -inf particles (scored zero) do not count as the best, and are not a fallback by themselves
    assert judge(step(1, ELBOW, ll=(-np.inf, -np.inf, -np.inf, 3.9)))[0] == ()


def test_likelihood_rule_uses_lambda_when_the_reference_is_about_zero():
    """The Bhattacharyya score: the start frame scores ~0, the scale is lambda (20)."""
    config = preset("paper")
    assert config.likelihood_lambda == 20.0
    first = step(1, ELBOW, ll=(-3.0, -2.0, -1.0, -0.001))
    ok = step(1, ELBOW, ll=(-20.0, -20.0, -20.0, -0.001 - 0.6 * 20.0 + 1e-6))
    gone = step(1, ELBOW, ll=(-20.0,) * 4)  # BC = 0 everywhere: the arm is not there
    assert judge(ok, first, config)[0] == ()
    assert judge(gone, first, config)[0] == ("likelihood",)
    # without the config the scale would be |ref| = 0.001 and a tiny drop would fire
    assert judge(step(1, ELBOW, ll=(-0.01,) * 4), first)[0] == ("likelihood",)


def test_fallback_rule_replaces_the_likelihood_rule():
    reasons, _ = judge(step(1, ELBOW, ll=(-np.inf,) * 4, fallback=True))
    assert reasons == ("fallback",)


def test_ess_rule():
    assert judge(step(1, ELBOW, ess=ESS_COLLAPSE))[0] == ()
    assert judge(step(1, ELBOW, ess=ESS_COLLAPSE - 0.01))[0] == ("ess",)


def test_speed_rule_against_the_previous_estimate():
    # the elbow moves along the sphere (the bone rule stays quiet): a chord of exactly 150 mm
    # is allowed, a little more is not
    def on_sphere(chord):
        angle = 2.0 * math.asin(chord / (2.0 * RADIUS))
        return SHOULDER + RADIUS * np.array([math.sin(angle), 0.0, -math.cos(angle)])

    assert judge(step(1, on_sphere(MAX_STEP_MM)))[0] == ()
    assert judge(step(1, on_sphere(MAX_STEP_MM + 0.01)))[0] == ("speed",)
    nan = judge(step(1, np.full(3, np.nan)))[0]
    assert "speed" in nan and "bone" in nan  # a NaN estimate is implausible


def test_bone_rule_and_a_tracked_root():
    off = BONE_TOLERANCE * RADIUS
    assert judge(step(1, ELBOW + [0.0, 0.0, off - 1e-6]))[0] == ()
    assert judge(step(1, ELBOW + [0.0, 0.0, off + 1e-6]))[0] == ("bone",)
    # a tracked root: no bone rule; bounded and speed apply
    root0 = step(0, SHOULDER)
    root1 = step(0, SHOULDER + [MAX_STEP_MM + 1.0, 0.0, 0.0], bounded=True)
    detector = LostDetector()
    detector(event(0, root0, step(1, ELBOW)))
    v = detector(event(1, root1, step(1, ELBOW, centre=root1.estimate)))
    assert v.joints[0].reasons == ("bounded", "speed")
    assert v.joints[0].reason == "bounded+speed"
    assert v.joints[1].reasons == ("bone",)  # the elbow was left 150 mm off its new centre


def test_every_reason_at_once_in_order():
    reasons, _ = judge(
        step(1, ELBOW + [0.0, 400.0, 0.0], ll=(-np.inf,) * 4, ess=1.0, fallback=True)
    )
    assert reasons == ("fallback", "ess", "speed", "bone")


def test_held_root_is_never_lost_and_summary_counts():
    detector = LostDetector()
    detector(event(0, held(), step(1, ELBOW)))
    detector(event(1, held(), step(1, ELBOW, ess=1.0)))
    detector(event(2, held(), step(1, ELBOW, ess=3.0)))
    e3 = event(3, held(), step(1, ELBOW, ll=(0.0,) * 4, ess=5.0))
    detector(e3)
    assert detector(e3) is detector(e3)  # the same event again: not counted twice
    summary = detector.summary()
    assert summary["shoulder"].held and summary["shoulder"].lost_frames == ()
    assert math.isnan(summary["shoulder"].median_ess)
    elbow = summary["elbow"]
    assert elbow.frames == 3 and elbow.lost_frames == (1, 3) and elbow.first_lost == 1
    assert elbow.reasons == {"ess": 1, "likelihood": 1}
    assert elbow.median_ess == 3.0
    assert detector.any_lost and detector.lost_frames == {"shoulder": [], "elbow": [1, 3]}
    assert elbow.as_dict() == {
        "lost_frames": [1, 3],
        "first_lost": 1,
        "lost_reasons": {"ess": 1, "likelihood": 1},
        "median_ess": 3.0,
    }


def test_the_detector_never_reads_the_ground_truth():
    class Trap:
        """Any use of it (indexing, numpy, truth, length, an attribute) fails the test."""

        def _fail(self, *args, **kwargs):
            raise AssertionError("the detector read the ground truth")

        __getitem__ = __array__ = __bool__ = __len__ = __iter__ = __float__ = _fail

        def __getattr__(self, name):
            self._fail()

    detector = LostDetector()
    for f, ll in enumerate([(1.0, 2.0, 3.0, 4.0), (0.0,) * 4]):
        e = event(f, held(), step(1, ELBOW, ll=ll))
        object.__setattr__(e, "ground_truth", Trap())
        object.__setattr__(e, "ground_truth_px", Trap())
        verdict = detector(e)
    assert verdict.joints[1].reasons == ("likelihood",)


@pytest.mark.parametrize("name", ["robust", "paper"])
def test_a_video_that_goes_dark_is_lost_from_frame_11(dark_clip, name):
    """The video is black from frame 10 (tests/conftest.py): from frame 11 on, the elbow and
    the wrist are lost at every frame, for a reason the image gives."""
    config = preset(name, particles=30, seed=1)
    events = {}
    clip = load_clip(dark_clip)
    result = run(clip, config, observers=[lambda e, img: events.update({e.frame: e})])
    assert sorted(events) == list(range(24))
    lost = result.lost.summary()
    for joint in ("right_elbow", "right_wrist"):
        flagged = set(lost[joint].lost_frames)
        assert set(range(11, 24)) <= flagged, (joint, sorted(flagged))
    # the reasons at the dark frames are the image's: likelihood, ESS or fallback
    again = LostDetector(config)
    for f in sorted(events):
        v = again(events[f])
        if f >= 11:
            for j in (1, 2):
                assert {"likelihood", "ess", "fallback"} & set(v.joints[j].reasons), (f, v)
    assert again.lost_frames == result.lost.lost_frames
    assert lost["right_shoulder"].held and not lost["right_shoulder"].lost_frames


def _arm_event(frame: int, bend_degrees: float, *, elbow_name: str = "right_elbow") -> FrameEvent:
    """A held shoulder, an elbow below it and a wrist whose bones make ``bend_degrees`` at
    the elbow (180: the arm straight)."""
    import dataclasses

    angle = math.radians(bend_degrees)
    wrist = ELBOW + RADIUS * np.array([math.sin(angle), 0.0, math.cos(angle)])
    shoulder = dataclasses.replace(held(), name="right_shoulder")
    elbow = dataclasses.replace(step(1, ELBOW), name=elbow_name)
    hand = dataclasses.replace(step(1, wrist, centre=ELBOW), joint=2, name="right_wrist", parent=1)
    return FrameEvent(
        frame=frame,
        time=frame / 25.0,
        joints=(shoulder, elbow, hand),
        estimate=np.stack([SHOULDER, ELBOW, wrist]),
        estimate_px=np.zeros((3, 2)),
    )


def test_fold_rule_flags_a_forearm_bent_further_than_an_elbow_bends():
    from jcmm_viz.lost import MAX_ELBOW_FLEXION

    limit = 180.0 - MAX_ELBOW_FLEXION  # 30 degrees between the bones
    for bend, reasons in ((limit + 0.01, ()), (limit - 0.01, ("fold",)), (5.0, ("fold",))):
        detector = LostDetector()
        detector(_arm_event(0, bend + 2.0))  # a step of 10 mm: no other rule fires
        verdict = detector(_arm_event(1, bend))
        assert verdict.joints[2].reasons == reasons, bend
        assert verdict.joints[1].reasons == ()  # the elbow itself is where it should be
    detector = LostDetector()
    detector(_arm_event(0, 178.0))
    assert detector(_arm_event(1, 180.0)).joints[2].reasons == ()  # straight: fine
    assert detector.summary()["right_wrist"].reasons == {}
    for frame, bend in enumerate((40.0, 35.0, 31.0, 27.0, 23.0), start=2):
        detector(_arm_event(frame, bend))  # the speed rule fires on the first, 564 mm away
    assert detector.summary()["right_wrist"].reasons == {"speed": 1, "fold": 2}
    assert detector.summary()["right_wrist"].lost_frames == (2, 5, 6)
    # A middle joint that is not an elbow is not judged so; the rule can be switched off.
    other = LostDetector()
    other(_arm_event(0, 7.0, elbow_name="right_knuckle"))
    assert other(_arm_event(1, 5.0, elbow_name="right_knuckle")).joints[2].reasons == ()
    assert LostDetector().thresholds()["max_elbow_flexion"] == MAX_ELBOW_FLEXION  # in --metrics
    off = LostDetector(max_elbow_flexion=180.0)
    off(_arm_event(0, 7.0))
    assert off(_arm_event(1, 5.0)).joints[2].reasons == ()
