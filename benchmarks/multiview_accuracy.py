"""What each camera adds: wrist and elbow error with 1, 2 and 3 views of the same motion.

Renders 3-view clips (``jcmm-viz synth --views 3``) of the frontal, depth and fast motions and
of the two CMU motion-capture files (when ``../shared/data/mocap`` is there), tracks each with
its first 1, 2 and 3 views (robust preset, N particles per joint), and prints the mean 3D
error of the wrist and the elbow and the frames lost (> 100 mm), per clip and view count.

    python benchmarks/multiview_accuracy.py [--particles 100] [--frames 150] [--seeds 0,1]
    python benchmarks/multiview_accuracy.py --seeds 0 --set track_root=on --set root_flow=off
    python benchmarks/multiview_accuracy.py --body moving --seeds 0,1   # the body moves

``--set FIELD=VALUE`` (repeatable) changes a knob of the robust preset for every run.
``--body moving`` renders the body moving (``synth --body lunge`` for the synthetic motions,
``--body mocap`` for the motion capture: its own shoulder motion), so the root is tracked, and
prints the shoulder's error too.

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


def render(
    out: Path, frames: int, seeds: list[int], views: int, moving: bool = False
) -> list[tuple[str, Path]]:
    from jcmm_viz.bvh import camera_arm
    from jcmm_viz.errors import ClipError
    from jcmm_viz.synth import write_clip

    clips = []
    for seed in seeds:
        for motion in MOTIONS:
            name = f"{motion}-{seed}"
            _, sidecar = write_clip(
                out, frames=frames, seed=seed, motion=motion, name=name, views=views,
                body="lunge" if moving else "still",
            )  # fmt: skip
            clips.append((name, sidecar))
        for bvh in BVH_FILES:
            path = MOCAP / bvh
            if not path.exists():
                continue
            name = f"{path.stem.split('_', 3)[-1]}-{seed}"
            # The whole motion may leave a view (the punch ends at the camera): take the
            # longest start of it, in steps of 30 frames, that every view keeps in sight.
            for length in range(frames, 0, -30):
                try:
                    arm = camera_arm(path, seed=seed, frames=length, pin_shoulder=not moving)
                    _, sidecar = write_clip(
                        out, seed=seed, name=name, trajectory=arm, views=views,
                        body="mocap" if moving else "still",
                    )  # fmt: skip
                except (ValueError, ClipError) as exc:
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
        "shoulder": summary["right_shoulder"].mean_3d,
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
    parser.add_argument("--body", choices=("still", "moving"), default="still")
    args = parser.parse_args(argv)
    moving = args.body == "moving"
    from jcmm_viz.config import ConfigError, parse_overrides

    try:
        changes = parse_overrides(args.set)
    except ConfigError as exc:
        parser.error(f"--set {exc}")
    seeds = [int(s) for s in args.seeds.split(",")]
    counts = [int(v) for v in args.views.split(",")]
    with tempfile.TemporaryDirectory(prefix="multiview_") as tmp:
        out = args.keep or Path(tmp)
        clips = render(out, args.frames, seeds, max(counts), moving)
        rows = []
        for name, sidecar in clips:
            row = {"clip": name}
            for k in counts:
                row[k] = track(sidecar, k, args.particles, 0, changes)
            rows.append(row)
            cells = "  ".join(
                f"{k} views: "
                + (f"shoulder {row[k]['shoulder']:6.1f} " if moving else "")
                + f"wrist {row[k]['wrist']:6.1f} elbow {row[k]['elbow']:6.1f} "
                f"lost {row[k]['lost']:3d}/{row[k]['frames']}"
                for k in counts
            )
            print(f"{name:<16} {cells}", flush=True)
    print()
    what = "shoulder / wrist / elbow" if moving else "wrist / elbow"
    header = "| clip | " + " | ".join(f"{k} view{'s' * (k > 1)}: {what} mm, lost" for k in counts)
    print(header + " |")
    print("|---" * (len(counts) + 1) + "|")
    for row in rows:
        cells = [
            (f"{row[k]['shoulder']:.1f} / " if moving else "")
            + f"{row[k]['wrist']:.1f} / {row[k]['elbow']:.1f}, {row[k]['lost']}/{row[k]['frames']}"
            for k in counts
        ]
        print(f"| {row['clip']} | " + " | ".join(cells) + " |")
    means = [
        {part: np.mean([r[k][part] for r in rows]) for part in ("shoulder", "wrist", "elbow")}
        for k in counts
    ]
    print(
        "| mean | "
        + " | ".join(
            (f"{m['shoulder']:.1f} / " if moving else "")
            + f"{m['wrist']:.1f} / {m['elbow']:.1f}, {sum(r[k]['lost'] for r in rows)}"
            for m, k in zip(means, counts, strict=True)
        )
        + " |"
    )
    changed = f", {' '.join(args.set)}" if args.set else ""
    body = ", the body moving" if moving else ""
    print(
        f"\nrobust preset{changed}, N={args.particles}, seeds {args.seeds}, {args.frames} frames"
        f"{body}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
