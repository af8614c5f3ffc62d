"""The pictures of docs/real-footage.md, drawn from one tracked run of the real footage.

Tracks ``../shared/data/real/pose2sim-demo/demo.json`` (all four views, robust defaults,
N=200, seed 0) over frames 0-59 and writes, with OpenCV only:

* ``docs/images/real_footage_views.png``: each view around the arm at the frames given
  (reference green, estimate red, the shoulder's particles magenta, the wrist's cyan);
* ``docs/images/real_footage_error.png``: the 3D error of each joint over time;
* with ``--late FRAMES``, ``docs/images/real_footage_late.png``: the four views at frames
  past the reference (60-99; the estimate only, the particles as above);
* with ``--motion FRAMES``, ``docs/images/real_footage_motion.png``: each view around the
  shoulder at those frames, with the corner tracks its image-motion step came from
  (``JointStep.image_motion``, yellow, drawn 4 times as long as they are), the shoulder's
  estimate (red) and its reference (green);
* with ``--moving-px PX``, ``docs/images/real_footage_moving_tracks.png``: the shoulder's
  and the wrist's 3D error over time with ``root_flow_moving_px`` PX against the defaults;
* with ``--late-reference SIDECAR`` (benchmarks/pose2sim_reference.py's re-creation of the
  reference for all 100 frames), the late picture draws that reference too, and
  ``docs/images/real_footage_error_all.png`` plots each joint's error over frames 1-99: the
  data's reference up to frame 59, the re-creation past it (the whole clip is tracked);
* with ``--single FRAMES``, ``docs/images/real_footage_single_views.png``: each view tracked
  alone with the reference's shoulder and elbow handed to it every frame
  (``benchmarks/real_footage.py --given``), at those frames: what one view makes of the
  forearm when everything above it is right.

    python scripts/real_footage_figures.py [--frames 12,24,40] [--seed 0] [--single 5,20,30,45]
        [--late 62,70,78,86,94] [--motion 10,20,70] [--moving-px 0]
        [--late-reference /tmp/demo_all.json]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "real" / "pose2sim-demo"
OUT = ROOT / "docs" / "images"
FRAMES = 60  # the reference covers frames 0-59
GREEN, RED, MAGENTA, CYAN = (0, 200, 0), (0, 0, 255), (255, 0, 255), (255, 255, 0)
YELLOW = (0, 210, 255)
MOTION_GAIN = 4.0  # the tracks are drawn this many times as long as they are
JOINT_COLOURS = ((255, 128, 0), (0, 160, 255), (0, 0, 220))  # shoulder, elbow, wrist (BGR)


def _px(point) -> tuple[int, int]:
    return int(round(point[0])), int(round(point[1]))


def _draw(image, camera, event, reference=None, crop: int = 560, size: int = 280) -> np.ndarray:
    """The view around the elbow: the particles, the estimate (red) and ``reference`` (green;
    the event's ground truth when None)."""
    out = image.copy()
    reference = event.ground_truth if reference is None else reference
    for step, colour in ((event.joints[0], MAGENTA), (event.joints[2], CYAN)):
        if step.n_particles:
            for p in camera.project(step.particles)[0][::3]:
                cv2.circle(out, _px(p), 3, colour, -1)
    poses = [(event.estimate, RED)]
    if reference is not None:
        poses.insert(0, (reference, GREEN))
    for pose, colour in poses:
        uv = camera.project(np.nan_to_num(pose))[0]
        known = np.isfinite(pose).all(axis=1)
        for a, b in ((0, 1), (1, 2)):
            if known[a] and known[b]:
                cv2.line(out, _px(uv[a]), _px(uv[b]), colour, 4, cv2.LINE_AA)
        for p in uv[known]:
            cv2.circle(out, _px(p), 7, colour, -1)
    shown = reference if reference is not None and np.isfinite(reference[1]).all() else None
    shown = event.estimate if shown is None else shown
    return _crop(out, camera.project(shown[1])[0], crop, size)


def _crop(image: np.ndarray, centre, crop: int, size: int) -> np.ndarray:
    """The ``crop`` px square of ``image`` around ``centre`` (kept inside it), at ``size``."""
    x0 = int(np.clip(centre[0] - crop / 2, 0, image.shape[1] - crop))
    y0 = int(np.clip(centre[1] - crop / 2, 0, image.shape[0] - crop))
    return cv2.resize(image[y0 : y0 + crop, x0 : x0 + crop], (size, size))


def _draw_motion(image, camera, event, view: int, reference=None, crop: int = 360, size: int = 280):
    """The view around the shoulder: the corner tracks of its image-motion step (yellow,
    MOTION_GAIN times their length, from each corner's last-frame pixel), its estimate (red),
    its reference (green; the event's ground truth when None). Returns the tile and how many
    tracks the view had."""
    out = image.copy()
    reference = event.ground_truth if reference is None else reference
    root = event.joints[0]
    tracks = root.image_motion.get(view, np.zeros((0, 2, 2)))
    for start, end in tracks:
        tip = start + MOTION_GAIN * (end - start)
        cv2.circle(out, _px(start), 2, YELLOW, -1)
        cv2.line(out, _px(start), _px(tip), YELLOW, 2, cv2.LINE_AA)
    points = [(event.estimate[0], RED)]
    if reference is not None and np.isfinite(reference[0]).all():
        points.insert(0, (reference[0], GREEN))
    for point, colour in points:
        cv2.circle(out, _px(camera.project(point)[0]), 6, colour, -1)
    return _crop(out, camera.project(event.estimate[0])[0], crop, size), len(tracks)


def _label(tile: np.ndarray, text: str) -> None:
    cv2.putText(tile, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(tile, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1)


def _plot(
    errors: np.ndarray, names, width: int = 900, height: int = 320, colours=JOINT_COLOURS,
    mark: int | None = None,
) -> np.ndarray:  # fmt: skip
    """Each column of ``errors`` (frames 1.., mm) as a curve, the 100 mm "lost" line red, and
    with ``mark`` a dashed line at that frame (where the data's reference ends)."""
    canvas = np.full((height, width, 3), 255, np.uint8)
    left, right, top, bottom = 60, 20, 20, 40
    top_mm = max(200.0, float(np.nanmax(errors)) * 1.05)
    frames = np.arange(1, len(errors) + 1)

    def xy(frame, mm):
        x = left + (frame - 1) / max(len(errors) - 1, 1) * (width - left - right)
        y = height - bottom - mm / top_mm * (height - top - bottom)
        return int(x), int(y)

    for mm in range(0, int(top_mm) + 1, 50):
        cv2.line(canvas, xy(1, mm), xy(len(errors), mm), (225, 225, 225), 1)
        cv2.putText(canvas, f"{mm}", (8, xy(1, mm)[1] + 4), 0, 0.4, (90, 90, 90), 1)
    cv2.line(canvas, xy(1, 100), xy(len(errors), 100), (120, 120, 255), 1)  # "lost"
    if mark is not None:
        for mm in range(0, int(top_mm), 12):
            cv2.line(canvas, xy(mark, mm), xy(mark, min(mm + 6, top_mm)), (90, 90, 90), 1)
        cv2.putText(canvas, "our reference ->", (xy(mark, 0)[0] + 6, top + 12), 0, 0.45, (90,) * 3)
    for f in range(0, len(errors) + 1, 10):
        cv2.putText(canvas, f"{f}", (xy(max(f, 1), 0)[0] - 6, height - 18), 0, 0.4, (90,) * 3, 1)
    cv2.putText(canvas, "frame", (width // 2 - 20, height - 4), 0, 0.45, (60,) * 3, 1)
    cv2.putText(canvas, "mm", (8, 14), 0, 0.45, (60,) * 3, 1)
    legend = max(170, 20 + max(cv2.getTextSize(n, 0, 0.5, 2)[0][0] for n in names))
    for j, name in enumerate(names):
        pts = [xy(f, e) for f, e in zip(frames, errors[:, j], strict=True) if np.isfinite(e)]
        cv2.polylines(canvas, [np.array(pts)], False, colours[j], 2, cv2.LINE_AA)
        cv2.putText(canvas, name, (width - legend, 30 + 18 * j), 0, 0.5, colours[j], 2)
    return canvas


def _tracked_tiles(
    clip, wanted, seed: int, label, make=None, stop: int | None = FRAMES, motion=(), changes=None,
    late_truth=None, estimates=None,
):  # fmt: skip
    """Track ``clip`` (robust, N=200, frames 0 to ``stop`` - 1): its metrics, per frame in
    ``wanted`` one drawn tile per view, labelled ``label(view name, frame, wrist mm)`` (the
    wrist None where no reference knows it; past the data's reference, ``late_truth``'s
    ground truth is the reference), and per frame in ``motion`` one image-motion tile per
    view (:func:`_draw_motion`). ``estimates``: a dict that gets each frame's estimate."""
    from jcmm_viz.config import preset
    from jcmm_viz.filters import make_filter
    from jcmm_viz.metrics import MetricsCollector
    from jcmm_viz.pipeline import track

    metrics = MetricsCollector(clip.skeleton.joints)
    config = preset("robust", particles=200, seed=seed, **(changes or {}))
    tiles, motions = {}, {}
    for event, images in track(clip, config, stop=stop, make=make or make_filter):
        metrics(event)
        if estimates is not None:
            estimates[event.frame] = np.array(event.estimate)
        reference = event.ground_truth
        if reference is None and late_truth is not None:
            reference = late_truth.ground_truth_at(event.frame)
        if event.frame in motion:
            motions[event.frame] = []
            for v, (view, image) in enumerate(zip(clip.views, images, strict=True)):
                tile, count = _draw_motion(image, view.camera, event, v, reference)
                _label(tile, f"{view.name} frame {event.frame}: {count} tracks")
                motions[event.frame].append(tile)
        if event.frame in wanted:
            images = images if len(clip.views) > 1 else (images,)
            known = reference is not None and np.isfinite(reference[2]).all()
            wrist = np.linalg.norm(event.estimate[2] - reference[2]) if known else None
            tiles[event.frame] = []
            for view, image in zip(clip.views, images, strict=True):
                tile = _draw(image, view.camera, event, reference)
                _label(tile, label(view.name, event.frame, wrist))
                tiles[event.frame].append(tile)
    return metrics, tiles, motions


def main(argv: list[str] | None = None) -> int:
    from jcmm_viz.clip import load_clip

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", default="12,24,40")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--single", metavar="FRAMES", help="Also the single views' picture.")
    parser.add_argument(
        "--late", metavar="FRAMES", help="Also the picture of frames past the reference (60-99)."
    )
    parser.add_argument(
        "--motion", metavar="FRAMES", help="Also the picture of the shoulder's image motion."
    )
    parser.add_argument(
        "--moving-px",
        type=float,
        metavar="PX",
        help="Also the shoulder's and the wrist's error with root_flow_moving_px PX against "
        "the defaults (real_footage_moving_tracks.png).",
    )
    parser.add_argument(
        "--late-reference",
        type=Path,
        metavar="SIDECAR",
        help="benchmarks/pose2sim_reference.py's sidecar: drawn past frame 59, and the error"
        " over the whole clip plotted (real_footage_error_all.png).",
    )
    args = parser.parse_args(argv)
    if not (DATA / "demo.json").is_file():
        print(f"skipped: {DATA} is not here")
        return 0
    wanted = [int(f) for f in args.frames.split(",")]
    late = [int(f) for f in args.late.split(",")] if args.late else []
    motion = [int(f) for f in args.motion.split(",")] if args.motion else []
    clip = load_clip(DATA / "demo.json")
    late_truth = load_clip(args.late_reference) if args.late_reference else None
    estimates: dict[int, np.ndarray] = {}

    def label(view, frame, mm):
        return f"{view} frame {frame}" + ("" if mm is None else f" wrist {mm:.0f} mm")

    # One run serves both pictures: the tracker is causal, and the metrics skip the frames
    # past the reference, so frames 0-59 and the error plot are those of a 60-frame run.
    metrics, tiles, motions = _tracked_tiles(
        clip, wanted + late, args.seed, label,
        stop=None if late or late_truth or max(motion, default=0) >= FRAMES else FRAMES,
        motion=motion, late_truth=late_truth, estimates=estimates,
    )  # fmt: skip
    OUT.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(
        str(OUT / "real_footage_views.png"), np.vstack([np.hstack(tiles[f]) for f in wanted])
    )
    cv2.imwrite(
        str(OUT / "real_footage_error.png"), _plot(metrics.per_frame_3d(), clip.skeleton.joints)
    )
    summary = metrics.summary()
    print(" ".join(f"{j} {summary[j].mean_3d:.1f} mm" for j in clip.skeleton.joints))
    print(f"wrote {OUT / 'real_footage_views.png'} and {OUT / 'real_footage_error.png'}")
    if args.single:
        single_views([int(f) for f in args.single.split(",")], args.seed)
    if motion:
        path = OUT / "real_footage_motion.png"
        cv2.imwrite(str(path), np.vstack([np.hstack(motions[f]) for f in motion]))
        print(f"wrote {path}")
    if late_truth is not None:
        whole = _whole_errors(estimates, clip, late_truth)
        path = OUT / "real_footage_error_all.png"
        cv2.imwrite(str(path), _plot(whole, clip.skeleton.joints, mark=FRAMES))
        late_means = np.nanmean(whole[FRAMES - 1 :], axis=0)
        print("frames 60-99: " + " ".join(f"{m:.1f}" for m in late_means) + f"; wrote {path}")
    if args.moving_px is not None:
        theirs_at: dict[int, np.ndarray] = {}
        moved, _, _ = _tracked_tiles(
            clip, [], args.seed, label, changes={"root_flow_moving_px": args.moving_px},
            stop=None if late_truth else FRAMES, estimates=theirs_at,
        )  # fmt: skip
        ours, theirs = metrics.per_frame_3d(), moved.per_frame_3d()
        if late_truth is not None:  # the whole clip, past the data's reference too
            ours = _whole_errors(estimates, clip, late_truth)
            theirs = _whole_errors(theirs_at, clip, late_truth)
        both = np.stack([ours[:, 0], theirs[:, 0], ours[:, 2], theirs[:, 2]], axis=1)
        names = [
            "shoulder, defaults",
            f"shoulder, moving px {args.moving_px:g}",
            "wrist, defaults",
            f"wrist, moving px {args.moving_px:g}",
        ]
        colours = [(255, 190, 120), (255, 90, 0), (150, 150, 255), (0, 0, 200)]
        path = OUT / "real_footage_moving_tracks.png"
        mark = FRAMES if late_truth is not None else None
        cv2.imwrite(str(path), _plot(both, names, colours=colours, mark=mark))
        print(f"wrote {path}")
    if late:  # the estimate only past the reference: nothing says where the arm is
        path = OUT / "real_footage_late.png"
        cv2.imwrite(str(path), np.vstack([np.hstack(tiles[f]) for f in late]))
        print(f"wrote {path}")
    return 0


def _real_footage():
    """benchmarks/real_footage.py, whose scoring and given joints these figures share."""
    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    import real_footage

    return real_footage


def _whole_errors(estimates: dict[int, np.ndarray], clip, late_truth) -> np.ndarray:
    """``(frames - 1, 3)`` mm: each joint's 3D error at frames 1.., against the clip's ground
    truth where it has one and ``late_truth``'s past it (NaN where neither knows it)."""
    whole = np.full((clip.frame_count - 1, len(clip.skeleton.joints)), np.nan)
    for frame, errors in _real_footage().frame_errors(estimates, clip, late_truth).items():
        if frame > 0:
            whole[frame - 1] = errors
    return whole


def single_views(wanted: list[int], seed: int) -> None:
    """Each view alone, its shoulder and elbow given, at the ``wanted`` frames: a row a view."""
    from jcmm_viz.clip import load_clip

    given_joints = _real_footage().given_joints
    rows = []
    for cam in ("cam01", "cam02", "cam03", "cam04"):
        clip = load_clip(DATA / f"{cam}.json")
        metrics, tiles, _ = _tracked_tiles(
            clip, wanted, seed,
            lambda view, frame, mm, cam=cam: f"{cam} alone, f{frame}: wrist {mm:.0f} mm",
            make=given_joints(clip, ("right_shoulder", "right_elbow")),
        )  # fmt: skip
        rows.append(np.hstack([tiles[f][0] for f in wanted]))
        wrist = metrics.summary()["right_wrist"].mean_3d
        print(f"{cam} alone, shoulder and elbow given: wrist {wrist:.1f} mm")
    path = OUT / "real_footage_single_views.png"
    cv2.imwrite(str(path), np.vstack(rows))
    print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
