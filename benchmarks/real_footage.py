"""The tracker on real footage: Pose2Sim's demo (four calibrated cameras, a man who lunges
sideways and swings his right arm; ``../shared/data/real/pose2sim-demo``, its README).

Tracks ``demo.json`` (all four views) and, with ``--single``, each view's own ``cam0N.json``,
with the robust defaults (or ``--set FIELD=VALUE`` changes), over several seeds, and prints
per configuration the mean 3D error of shoulder, elbow and wrist against the triangulated
reference over frames 1-59 (frame 0 is given), the wrist's mean error in the (first) view's
image in px, the frames whose wrist is off by more than 100 mm, and two times per frame, each
the median over the seeds: tracking (a frame's step and the wait for its decoded views) and
"in all" (the whole run, the one-off background pass included, over the frames tracked; as
``jcmm-viz track`` runs, each view is decoded once, the tracker scoring the frames the
background pass kept at their scoring level, ``pipeline.run(level_frames=True)``;
``--full-frames`` decodes each view again for tracking, as ``jcmm-viz record --video-size
full`` does). A
5-frame run first loads numba's compiled kernels, which no figure counts. ``--ablate`` also
runs the defaults with each cue of the robust preset turned off in turn and each part it
leaves off turned on; ``--late`` tracks the whole clip (100 frames) and also prints how
many of frames 60-99, past the reference, the lost-frame detector (which never reads the
reference) flags the wrist on: the frames 0-59 figures are those of a 60-frame run (the
tracker is causal), the times are over the 100 frames; ``--per-frame FILE.csv`` writes each frame's
error (the first seed) for the error-over-time plot of docs/real-footage.md. ``--given
JOINT,...`` also runs the defaults with those joints handed the reference every frame (the
filter still draws, scores and resamples them, then its estimate is replaced and its cloud
moved with it): how well the rest of the arm can do when those joints are exactly right;
with ``--single`` each view alone too (MediaPipe was handed the shoulder). ``--mediapipe``
with ``--single`` runs each view in MediaPipe's whole condition, the README's: the shoulder
given, and the arm scored after the one rotation and scale about it that fit the clip best.

    python benchmarks/real_footage.py                         # 4 views, seeds 0,1,2
    python benchmarks/real_footage.py --ablate --seeds 0,1
    python benchmarks/real_footage.py --late --seeds 0,1
    python benchmarks/real_footage.py --full-frames           # each view decoded twice
    python benchmarks/real_footage.py --single --seeds 0
    python benchmarks/real_footage.py --set foreground_threshold=30 --set particles=300
    python benchmarks/real_footage.py --given shoulder --given shoulder,elbow
    python benchmarks/real_footage.py --single --given shoulder
    python benchmarks/real_footage.py --single --mediapipe

Every figure printed was measured by this run; the reference is MediaPipe triangulated over
four views (a few centimetres of disagreement with a joint centre is nobody's error).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "real" / "pose2sim-demo"
FRAMES = 60  # the reference covers frames 0-59
LOST_MM = 100.0

#: The cues of the robust preset, each set to its paper value (off) in an ablation row.
CUES = {
    "root's image motion off (root_flow off)": {"root_flow": False},
    "root's image motion not followed": {"moving_root_follow_flow": False},
    "foreground off": {"foreground": False},
    "moving root held (Eqn 13)": {"track_moving_root": False},
    "full resolution": {"max_image_side": 0},
    "look-ahead off": {"multi_view_lookahead": 0.0},
    "no view outvoted (trim 0)": {"multi_view_trim": 0},
    "root's stride free (moving_root_max_speed 0)": {"moving_root_max_speed": 0.0},
    "root's tracks on the foreground alone (moving px 0)": {"root_flow_moving_px": 0.0},
}
#: Parts the robust preset leaves off, or settings it departs from, each tried in an
#: ablation row too.
VARIANTS = {
    "background known at 3 in 4 (share 0.75)": {"background_share": 0.75},
    "root context on (weight 1)": {"root_context": 1.0},
    "edges on (weight 0.03)": {"edge_weight": 0.03},
}


#: The demo's tracked joints, root first (the clip's skeleton).
JOINTS = ("right_shoulder", "right_elbow", "right_wrist")


def _joint_name(name: str) -> str:
    name = name.strip()
    return name if name.startswith("right_") else f"right_{name}"


def _short(joints: tuple[str, ...]) -> str:
    return "+".join(j.removeprefix("right_") for j in joints)


def given_joints(clip, names: tuple[str, ...]):
    """A filter factory for :func:`jcmm_viz.pipeline.run`: the joint-chain filter, except
    that each joint in ``names`` ends every frame that has a reference at the reference (its
    kept particles moved by the same shift), so its children start from the right place."""
    from jcmm_viz.filters import JCMMPF

    given = {clip.skeleton.joints.index(name) for name in names}

    class GivenJoints(JCMMPF):
        def _step_joint(self, j, frame, observation, estimate, velocity):
            step = super()._step_joint(j, frame, observation, estimate, velocity)
            reference = clip.ground_truth_at(frame)
            if j not in given or reference is None or not np.isfinite(reference[j]).all():
                return step
            self.particles[j] = self.particles[j] + (reference[j] - step.estimate)
            px = self.model.camera.project(reference[j])[0]
            return dataclasses.replace(step, estimate=reference[j], estimate_px=px)

    def make(model, config):
        if config.algorithm != "jcmm":
            raise SystemExit("--given needs the joint-chain filter (algorithm jcmm)")
        return GivenJoints(model, config)

    return make


def aligned_arm_errors(estimates: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``(F, K)`` 3D errors of ``estimates`` ``(F, K, 3)`` (joint 0 the shoulder, at the
    reference) after the one rotation and scale about the shoulder that best fit the whole
    clip's arm (least squares, Umeyama without translation; a proper rotation): MediaPipe's
    condition in the data's README ("handed the true shoulder position every frame and the
    best rotation and scale for the whole clip")."""
    ours = (estimates[:, 1:] - estimates[:, :1]).reshape(-1, 3)
    theirs = (reference[:, 1:] - reference[:, :1]).reshape(-1, 3)
    u, singular, vt = np.linalg.svd(ours.T @ theirs)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    rotation = vt.T @ d @ u.T
    scale = np.trace(np.diag(singular) @ d) / np.sum(ours**2)
    aligned = scale * ours @ rotation.T
    errors = np.linalg.norm(aligned - theirs, axis=1).reshape(len(estimates), -1)
    return np.concatenate([np.zeros((len(estimates), 1)), errors], axis=1)


def track(
    sidecar: Path,
    changes: dict,
    seed: int,
    frames: int,
    given: tuple[str, ...] = (),
    align: bool = False,
    late: bool = False,
    full_frames: bool = False,
    late_truth=None,
) -> dict:
    from jcmm_viz.clip import load_clip
    from jcmm_viz.config import preset
    from jcmm_viz.filters import make_filter
    from jcmm_viz.pipeline import run

    clip = load_clip(sidecar)
    config = preset("robust", **{"particles": 200, **changes, "seed": seed})
    make = given_joints(clip, given) if given else make_filter
    past: dict[int, np.ndarray] = {}  # the estimates past the reference, for late_truth

    def keep_late(event, _image) -> None:
        if event.frame >= FRAMES:
            past[event.frame] = np.array(event.estimate)

    result = run(
        clip, config, stop=None if late else frames, make=make, level_frames=not full_frames,
        observers=[keep_late] if late_truth is not None else [],
    )  # fmt: skip
    errors = result.metrics.per_frame_3d()
    joints = list(result.metrics.joints)
    summary = result.metrics.summary()
    means = {j: summary[j].mean_3d for j in joints}
    if align:
        reference = np.array([clip.ground_truth_at(f) for f in result.metrics.frames])
        known = np.isfinite(reference).all(axis=(1, 2))
        estimates = reference[known] + np.array(result.metrics.errors)[known]
        errors = aligned_arm_errors(estimates, reference[known])
        means = dict(zip(joints, errors.mean(axis=0), strict=True))
    wrist = errors[:, joints.index("right_wrist")]
    flagged = result.lost.lost_frames.get("right_wrist", [])
    return {
        **(late_errors(past, late_truth) if late_truth is not None else {}),
        "late": sum(f >= FRAMES for f in flagged) if late else None,
        "late_frames": max(0, result.frames - FRAMES) if late else None,
        **means,
        "wrist_px": summary["right_wrist"].mean_px,
        "lost": int(np.sum(wrist > LOST_MM)),
        "frames": int(np.isfinite(wrist).sum()),
        "ms": float(np.median(result.tracking_ms)),
        "total_ms": result.ms_per_frame["total"],  # the background pass included
        "errors": errors,
        "joints": joints,
    }


def frame_errors(estimates: dict[int, np.ndarray], *truths) -> dict[int, np.ndarray]:
    """Frame -> each joint's 3D error (mm, ``(K,)``, NaN where unknown) of ``estimates``
    (frame -> ``(K, 3)``) against the first of the clips ``truths`` with ground truth at that
    frame; the frames none of them knows are left out."""
    errors = {}
    for frame, estimate in sorted(estimates.items()):
        reference = next(
            (r for r in (truth.ground_truth_at(frame) for truth in truths) if r is not None), None
        )
        if reference is not None:
            errors[frame] = np.linalg.norm(estimate - np.asarray(reference, dtype=float), axis=1)
    return errors


def late_errors(estimates: dict[int, np.ndarray], truth) -> dict:
    """Each joint's mean 3D error over the frames past the reference where ``truth`` (the
    clip of benchmarks/pose2sim_reference.py) knows it, and the wrist frames off by more
    than 100 mm: ``late_<joint>``, ``late_lost``, ``late_known``."""
    errors = np.array(list(frame_errors(estimates, truth).values()))
    wrist = errors[:, JOINTS.index("right_wrist")]
    known = np.isfinite(wrist)
    return {
        **{f"late_{j}": float(np.nanmean(errors[:, i])) for i, j in enumerate(JOINTS)},
        "late_lost": int(np.sum(wrist[known] > LOST_MM)),
        "late_known": int(known.sum()),
    }


def report(label: str, runs: list[dict]) -> None:
    def mean(key):
        return float(np.mean([r[key] for r in runs]))

    def median(key):
        return float(np.median([r[key] for r in runs]))

    each = " ".join(f"{r['right_wrist']:.1f}" for r in runs)
    late = ""
    if runs[0]["late"] is not None:
        flags = " / ".join(str(r["late"]) for r in runs)
        late = f"  late wrist flags {flags} of {runs[0]['late_frames']}"
    if "late_lost" in runs[0]:
        late += (
            f"  frames {FRAMES}-99: shoulder {mean('late_right_shoulder'):6.1f}  elbow"
            f" {mean('late_right_elbow'):6.1f}  wrist {mean('late_right_wrist'):6.1f},"
            f" wrist > 100 mm {sum(r['late_lost'] for r in runs)}/"
            f"{sum(r['late_known'] for r in runs)}"
        )
    print(
        f"{label:<44} shoulder {mean('right_shoulder'):6.1f}  elbow {mean('right_elbow'):6.1f}"
        f"  wrist {mean('right_wrist'):6.1f} ({each}), {mean('wrist_px'):5.1f} px  wrist > 100 mm "
        f"{sum(r['lost'] for r in runs)}/{sum(r['frames'] for r in runs)}"
        f"  {median('ms'):5.1f} ms/frame tracking, {median('total_ms'):5.1f} in all{late}",
        flush=True,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="0,1,2", help="Tracker seeds (0,1,2).")
    parser.add_argument("--frames", type=int, default=FRAMES)
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument(
        "--ablate", action="store_true", help="Each cue off (and each part left off, on), too."
    )
    parser.add_argument("--single", action="store_true", help="Each view alone, too.")
    parser.add_argument(
        "--mediapipe",
        action="store_true",
        help="With --single, each view alone in MediaPipe's condition too: the shoulder given"
        " and the arm scored after the best rotation and scale for the clip.",
    )
    parser.add_argument(
        "--late",
        action="store_true",
        help="Track all 100 frames; also count the wrist frames 60-99 the detector flags.",
    )
    parser.add_argument(
        "--full-frames",
        action="store_true",
        help="Track the full-size frames, decoding each view again after the background pass"
        " (as jcmm-viz record --video-size full does to show it): the time that costs.",
    )
    parser.add_argument("--per-frame", type=Path, metavar="FILE.csv")
    parser.add_argument(
        "--given",
        action="append",
        default=[],
        metavar="JOINT,...",
        help="Also run with these joints (shoulder, elbow, wrist) handed the reference every"
        " frame, each view alone too with --single (repeatable).",
    )
    parser.add_argument(
        "--late-reference",
        type=Path,
        metavar="SIDECAR",
        help="With --late, also score frames 60-99 of the four views against this clip's"
        " ground truth: benchmarks/pose2sim_reference.py's re-creation of the reference.",
    )
    args = parser.parse_args(argv)
    if args.late_reference is not None and not args.late:
        parser.error("--late-reference needs --late (frames 60-99 are tracked only then)")
    if not (DATA / "demo.json").is_file():
        print(f"skipped: {DATA} is not here (the real footage lives beside the project)")
        return 0
    seeds = [int(s) for s in args.seeds.split(",")]
    from jcmm_viz.config import ConfigError, parse_overrides

    try:
        base = parse_overrides(args.set)
    except ConfigError as exc:
        parser.error(f"--set {exc}")
    rows = [("4 views, defaults" + (f" {args.set}" if args.set else ""), base, ())]
    if args.ablate:
        cues = {**CUES, **VARIANTS}
        rows += [(f"4 views, {name}", {**base, **change}, ()) for name, change in cues.items()]
    givens = []
    for names in args.given:
        joints = tuple(_joint_name(name) for name in names.split(","))
        unknown = [j for j in joints if j not in JOINTS]
        if unknown:
            parser.error(f"--given {names}: no joint {', '.join(unknown)} (one of {JOINTS})")
        givens.append(joints)
        rows.append((f"4 views, given {_short(joints)}", base, joints))
    track(DATA / "demo.json", base, seeds[0], 5)  # numba's kernels loaded: no figure counts it

    late_truth = None
    if args.late_reference is not None:
        from jcmm_viz.clip import load_clip
        from jcmm_viz.errors import ClipError

        try:
            late_truth = load_clip(args.late_reference)
        except ClipError as exc:
            parser.error(f"--late-reference: {exc}")

    def over_seeds(name: str, changes: dict, given=(), align: bool = False) -> list[dict]:
        sidecar = DATA / f"{name}.json"
        truth = late_truth if name == "demo" else None
        run_args = (args.frames, given, align, args.late, args.full_frames, truth)
        return [track(sidecar, changes, seed, *run_args) for seed in seeds]

    first = None
    for label, changes, given in rows:
        runs = over_seeds("demo", changes, given)
        first = first or runs[0]
        report(label, runs)
    if args.single:
        for cam in ("cam01", "cam02", "cam03", "cam04"):
            report(f"{cam} alone", over_seeds(cam, base))
            for joints in givens:
                report(f"{cam} alone, given {_short(joints)}", over_seeds(cam, base, joints))
            if args.mediapipe:
                runs = over_seeds(cam, base, ("right_shoulder",), align=True)
                report(f"{cam} alone, MediaPipe's condition", runs)
    if args.per_frame:
        with args.per_frame.open("w", newline="") as f:
            out = csv.writer(f)
            out.writerow(["frame", *first["joints"]])
            for frame, row in enumerate(first["errors"], start=1):
                out.writerow([frame, *(f"{e:.2f}" for e in row)])
        print(f"wrote {args.per_frame}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
