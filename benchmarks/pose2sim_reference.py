"""Our own re-creation of the real footage's 3D reference, for all 100 frames: the data's README
says how its reference (frames 0-59) was made, and this script follows that recipe, so the
frames past it (60-99, which the README keeps for evaluation) can be scored too.

Two steps, because MediaPipe Pose 0.10.21 needs NumPy 1 and OpenCV's contrib build, which the
project's environment does not have (and should not: it is a measuring instrument here, not a
part of the tracker)::

    python3 -m venv /tmp/mpvenv && /tmp/mpvenv/bin/pip install mediapipe==0.10.21
    /tmp/mpvenv/bin/python benchmarks/pose2sim_reference.py detect /tmp/landmarks.json
    python benchmarks/pose2sim_reference.py triangulate /tmp/landmarks.json /tmp/demo_all.json
    python benchmarks/real_footage.py --late-reference /tmp/demo_all.json

``detect`` runs MediaPipe Pose (legacy solutions API, ``model_complexity=1``, smoothing off,
video mode) on every frame of each view and writes its 33 landmarks per frame (pixels and
visibility). ``triangulate`` then, per frame: picks each view's left/right labelling (the
combination of swaps whose triangulations reproject best; cam02 swaps them), triangulates
each right-arm joint by RANSAC over the view pairs (inliers within 50 px), a
visibility-weighted DLT on the inliers and a Gauss-Newton refinement on their pixels with
Cauchy weights (scale 20 px), and drops a frame's elbow and wrist where a bone is more than
50 mm off its median length (the README's gate). It writes ``demo.json`` again with that
ground truth for every frame (the video paths absolute) and prints how far it is from the
README's reference over frames 0-59: measured 1.8 / 2.4 / 1.4 mm median (shoulder / elbow /
wrist), 5.0 / 4.8 / 1.9 mm mean, with frame 81's elbow and wrist gated as the README's are.

It is not the held-out reference: a few millimetres from it where both exist, and nothing
here is read by the tracker (only the scores use it). Nothing is written into the project
or the data folder.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "real" / "pose2sim-demo"
VIEWS = ("cam01", "cam02", "cam03", "cam04")
#: MediaPipe Pose's landmark indices of the right and the left shoulder, elbow and wrist.
RIGHT, LEFT = (12, 14, 16), (11, 13, 15)
RANSAC_PX = 50.0
CAUCHY_PX = 20.0
GATE_MM = 50.0


def detect(out: Path) -> None:
    import cv2
    import mediapipe as mp

    landmarks = {}
    for name in VIEWS:
        video = cv2.VideoCapture(str(DATA / f"{name}.mp4"))
        pose = mp.solutions.pose.Pose(
            static_image_mode=False, model_complexity=1, smooth_landmarks=False
        )
        frames = []
        while True:
            ok, bgr = video.read()
            if not ok:
                break
            height, width = bgr.shape[:2]
            found = pose.process(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)).pose_landmarks
            if found is None:
                frames.append(None)
                continue
            frames.append([[p.x * width, p.y * height, p.visibility] for p in found.landmark])
        landmarks[name] = frames
        print(f"{name}: {len(frames)} frames, {sum(f is None for f in frames)} without a pose")
    out.write_text(json.dumps(landmarks))
    print(f"wrote {out}")


class Triangulator:
    """Each view's camera (the clip's calibration, distortion included) and its 3x4 matrix."""

    def __init__(self, cameras):
        self.cameras = cameras
        self.matrices = [c.K @ np.hstack([c.R, c.t.reshape(3, 1)]) for c in cameras]

    def dlt(self, pixels, views, weights=None) -> np.ndarray:
        rows = []
        weights = np.ones(len(views)) if weights is None else weights
        for (u, v), k, w in zip(pixels, views, weights, strict=True):
            p = self.matrices[k]
            rows += [w * (u * p[2] - p[0]), w * (v * p[2] - p[1])]
        x = np.linalg.svd(np.array(rows))[2][-1]
        return x[:3] / x[3]

    def residuals(self, point, pixels, views) -> np.ndarray:
        return np.array(
            [
                np.linalg.norm(self.cameras[k].project(point[None])[0][0] - uv)
                for uv, k in zip(pixels, views, strict=True)
            ]
        )

    def refine(self, point, pixels, views, weights, iterations: int = 10) -> np.ndarray:
        for _ in range(iterations):
            jacobians, errors, w = [], [], []
            for uv, k, vis in zip(pixels, views, weights, strict=True):
                camera = self.cameras[k]
                error = camera.project(point[None])[0][0] - uv
                jacobians.append(camera.projection_jacobian(point[None])[0])
                errors.append(error)
                cauchy = 1.0 / (1.0 + (np.linalg.norm(error) / CAUCHY_PX) ** 2)
                w += [vis * cauchy] * 2
            root_w = np.sqrt(np.array(w))
            a = np.vstack(jacobians) * root_w[:, None]
            b = -np.concatenate(errors) * root_w
            step = np.linalg.lstsq(a, b, rcond=None)[0]
            point = point + step
            if np.linalg.norm(step) < 1e-3:
                break
        return point

    def joint(self, pixels, visibility) -> np.ndarray:
        views = list(range(len(pixels)))
        best_key, inliers = None, views
        for a, b in itertools.combinations(views, 2):
            residuals = self.residuals(self.dlt([pixels[a], pixels[b]], [a, b]), pixels, views)
            agree = [k for k in views if residuals[k] < RANSAC_PX]
            key = (len(agree), -float(residuals[agree].sum()))
            if best_key is None or key > best_key:
                best_key, inliers = key, agree
        if len(inliers) < 2:
            inliers = views
        chosen = [pixels[k] for k in inliers]
        weights = np.array([visibility[k] for k in inliers])
        point = self.dlt(chosen, inliers, weights)
        return self.refine(point, chosen, inliers, weights)

    def labelling(self, marks) -> tuple[int, ...]:
        """Each view's swap of left and right (1) that makes the two arms agree best across the
        views; of two mirror combinations, the one with fewer swaps."""
        views = range(len(marks))
        best = None
        for swaps in itertools.product((0, 1), repeat=len(marks)):
            total = 0.0
            for j in range(3):
                for side in (RIGHT, LEFT):
                    other = LEFT if side is RIGHT else RIGHT
                    pixels = [marks[k][(other if swaps[k] else side)[j], :2] for k in views]
                    point = self.dlt(pixels, list(views))
                    total += np.minimum(self.residuals(point, pixels, list(views)), RANSAC_PX).sum()
            key = (round(total, 3), sum(swaps))
            if best is None or key < best[0]:
                best = (key, swaps)
        return best[1]

    def frame(self, marks) -> np.ndarray:
        swaps = self.labelling(marks)
        pose = []
        for j in range(3):
            index = [(LEFT if s else RIGHT)[j] for s in swaps]
            pixels = [marks[k][index[k], :2] for k in range(len(marks))]
            visibility = [marks[k][index[k], 2] for k in range(len(marks))]
            pose.append(self.joint(pixels, visibility))
        return np.array(pose)


def triangulate(landmarks_path: Path, out: Path) -> None:
    from jcmm_viz.clip import load_clip

    sidecar = DATA / "demo.json"
    clip = load_clip(sidecar)
    landmarks = json.loads(landmarks_path.read_text())
    names = [view.name for view in clip.views]
    triangulator = Triangulator([view.camera for view in clip.views])
    poses = []
    for f in range(clip.frame_count):
        marks = [landmarks[name][f] for name in names]
        if any(m is None for m in marks):
            poses.append(None)
            continue
        poses.append(triangulator.frame([np.asarray(m, dtype=float) for m in marks]))
    known = np.array([p for p in poses if p is not None])
    upper = np.median(np.linalg.norm(known[:, 1] - known[:, 0], axis=1))
    fore = np.median(np.linalg.norm(known[:, 2] - known[:, 1], axis=1))
    truth = []
    for p in poses:
        if p is None:
            truth.append(None)
            continue
        off = max(abs(np.linalg.norm(p[1] - p[0]) - upper), abs(np.linalg.norm(p[2] - p[1]) - fore))
        row = [[round(float(x), 3) for x in joint] for joint in p]
        truth.append([row[0], None, None] if off > GATE_MM else row)
    document = json.loads(sidecar.read_text())
    for view in document["views"]:
        view["video"] = str((DATA / view["video"]).resolve())
    given = document["ground_truth"]
    errors = []
    for f, reference in enumerate(given):
        if reference is None or truth[f] is None or None in truth[f]:
            continue
        errors.append(np.linalg.norm(np.array(reference) - np.array(truth[f]), axis=1))
    errors = np.array(errors)
    document["ground_truth"] = truth
    out.write_text(json.dumps(document))
    gated = [f for f, row in enumerate(truth) if row is not None and None in row]
    print(f"frames {len(truth)}; elbow and wrist gated at {gated}")
    print(
        f"against the README's reference, {len(errors)} frames (shoulder / elbow / wrist): "
        f"median {' / '.join(f'{e:.1f}' for e in np.median(errors, axis=0))} mm, "
        f"mean {' / '.join(f'{e:.1f}' for e in errors.mean(axis=0))} mm"
    )
    print(f"wrote {out}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    steps = parser.add_subparsers(dest="step", required=True)
    d = steps.add_parser("detect", help="MediaPipe's landmarks of every frame and view")
    d.add_argument("landmarks", type=Path)
    t = steps.add_parser("triangulate", help="the reference of every frame, as a sidecar")
    t.add_argument("landmarks", type=Path)
    t.add_argument("sidecar", type=Path)
    args = parser.parse_args(argv)
    if not DATA.is_dir():
        print(f"skipped: {DATA} is not here (the real footage lives beside the project)")
        return 0
    if args.step == "detect":
        try:
            import mediapipe  # noqa: F401
        except ImportError:
            parser.error(
                "detect needs MediaPipe Pose 0.10.21 in a venv of its own: python3 -m venv "
                "/tmp/mpvenv && /tmp/mpvenv/bin/pip install mediapipe==0.10.21"
            )
        detect(args.landmarks)
        return 0
    try:
        triangulate(args.landmarks, args.sidecar)
    except OSError as exc:
        if exc.filename == str(args.landmarks) and isinstance(exc, FileNotFoundError):
            parser.error(f"{args.landmarks}: no such file (run the detect step first)")
        parser.error(f"{exc.filename}: {exc.strerror}")
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        parser.error(f"{args.landmarks}: not the detect step's landmarks ({exc!r})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
