"""What each camera adds: wrist and elbow error with 1, 2 and 3 views of the same motion.

Renders 3-view clips (``jcmm-viz synth --views 3``) of the frontal, depth and fast motions and
of the two CMU motion-capture files (when ``../shared/data/mocap`` is there), tracks each with
its first 1, 2 and 3 views (robust preset, N particles per joint), and prints the mean 3D
error of the wrist and the elbow and the frames lost (> 100 mm), per clip and view count.

    python benchmarks/multiview_accuracy.py [--particles 100] [--frames 150] [--seeds 0,1]
    python benchmarks/multiview_accuracy.py --seeds 0 --set track_root=on --set root_flow=off

``--set FIELD=VALUE`` (repeatable) changes a knob of the robust preset for every run.

The issue's goals: three views at N=100, wrist and elbow at most 20 mm and no frame lost;
two views at most 30 mm. Every figure printed was measured by this run.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MOCAP = ROOT.parent / "shared" / "data" / "mocap"
MOTIONS = ("frontal", "depth", "fast")
BVH_FILES = ("cmu_02_05_punch_strike.bvh", "cmu_02_06_lift_arm.bvh")


def render(out: Path, frames: int, seeds: list[int], views: int) -> list[tuple[str, Path]]:
    from jcmm_viz.bvh import camera_arm
    from jcmm_viz.synth import write_clip

    clips = []
    for seed in seeds:
        for motion in MOTIONS:
            name = f"{motion}-{seed}"
            _, sidecar = write_clip(
                out, frames=frames, seed=seed, motion=motion, name=name, views=views
            )
            clips.append((name, sidecar))
        for bvh in BVH_FILES:
            path = MOCAP / bvh
            if not path.exists():
                continue
            name = f"{path.stem.split('_', 3)[-1]}-{seed}"
            # The whole motion may leave a view (the punch ends at the camera): take the
            # longest start of it, in steps of 30 frames, that every view keeps in sight.
            for length in range(frames, 0, -30):
                arm = camera_arm(path, seed=seed, frames=length)
                try:
                    _, sidecar = write_clip(out, seed=seed, name=name, trajectory=arm, views=views)
                except ValueError as exc:
                    print(f"{name}: {length} frames: {exc}", file=sys.stderr)
                    continue
                clips.append((f"{name} ({length} fr)", sidecar))
                break
    return clips


def track(sidecar: Path, views: int, particles: int, seed: int, changes=None) -> dict:
    from jcmm_viz.clip import load_clip
    from jcmm_viz.config import preset
    from jcmm_viz.pipeline import run

    clip = load_clip(sidecar)
    clip = clip.with_views([v.name for v in clip.views[:views]])
    t0 = time.perf_counter()
    result = run(
        clip, preset("robust", **{**(changes or {}), "particles": particles, "seed": seed})
    )
    seconds = time.perf_counter() - t0
    summary = result.metrics.summary()
    errors = result.metrics.per_frame_3d()
    joints = list(result.metrics.joints)
    lost = np.nanmax(errors[:, [joints.index("right_elbow"), joints.index("right_wrist")]], axis=1)
    return {
        "wrist": summary["right_wrist"].mean_3d,
        "elbow": summary["right_elbow"].mean_3d,
        "lost": int(np.sum(lost > 100.0)),
        "frames": len(errors),
        "ms": 1000.0 * seconds / max(result.frames, 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--particles", "-n", type=int, default=100)
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--seeds", default="0", help="Clip seeds, comma-separated (0).")
    parser.add_argument("--views", default="1,2,3", help="View counts to compare (1,2,3).")
    parser.add_argument("--keep", type=Path, help="Render the clips here and keep them.")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    args = parser.parse_args(argv)
    from jcmm_viz.config import ConfigError, parse_overrides

    try:
        changes = parse_overrides(args.set)
    except ConfigError as exc:
        parser.error(f"--set {exc}")
    seeds = [int(s) for s in args.seeds.split(",")]
    counts = [int(v) for v in args.views.split(",")]
    with tempfile.TemporaryDirectory(prefix="multiview_") as tmp:
        out = args.keep or Path(tmp)
        clips = render(out, args.frames, seeds, max(counts))
        rows = []
        for name, sidecar in clips:
            row = {"clip": name}
            for k in counts:
                row[k] = track(sidecar, k, args.particles, 0, changes)
            rows.append(row)
            cells = "  ".join(
                f"{k} views: wrist {row[k]['wrist']:6.1f} elbow {row[k]['elbow']:6.1f} "
                f"lost {row[k]['lost']:3d}/{row[k]['frames']}"
                for k in counts
            )
            print(f"{name:<16} {cells}", flush=True)
    print()
    header = "| clip | " + " | ".join(
        f"{k} view{'s' * (k > 1)}: wrist / elbow mm, lost" for k in counts
    )
    print(header + " |")
    print("|---" * (len(counts) + 1) + "|")
    for row in rows:
        cells = [
            f"{row[k]['wrist']:.1f} / {row[k]['elbow']:.1f}, {row[k]['lost']}/{row[k]['frames']}"
            for k in counts
        ]
        print(f"| {row['clip']} | " + " | ".join(cells) + " |")
    means = [
        (np.mean([r[k]["wrist"] for r in rows]), np.mean([r[k]["elbow"] for r in rows]))
        for k in counts
    ]
    print(
        "| mean | "
        + " | ".join(
            f"{w:.1f} / {e:.1f}, {sum(r[k]['lost'] for r in rows)}"
            for (w, e), k in zip(means, counts, strict=True)
        )
        + " |"
    )
    changed = f", {' '.join(args.set)}" if args.set else ""
    print(f"\nrobust preset{changed}, N={args.particles}, seeds {args.seeds}, {args.frames} frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
