"""Paired timing on the real footage: what a change of the defaults costs a frame of tracking,
measured in one process so that the machine's speed, which drifts over minutes, drifts for
both sides alike.

Learns the four views' backgrounds once (the defaults' pass, its frames kept at their scoring
level), loads numba's kernels with a 5-frame run that no figure counts, then tracks
``demo.json`` (four views, N=200, seed 0, frames 0-59) ``--pairs`` times with each
configuration in turn, A then B, and prints each run's median time a frame of tracking, the
median over the runs of each, and B's over A's. Only the tracking is timed: the background
pass is shared, so a change that alters it (``foreground``, ``background_*``) is not
measured here (``benchmarks/real_footage.py`` times it).

    python benchmarks/real_footage_pairs.py --b root_flow_moving_px=0
    python benchmarks/real_footage_pairs.py --b edge_weight=0.03 --pairs 4
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "real" / "pose2sim-demo"
FRAMES = 60


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--a", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--b", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--pairs", type=int, default=6)
    args = parser.parse_args(argv)
    if args.pairs < 1:
        parser.error("--pairs must be at least 1")
    if not (DATA / "demo.json").is_file():
        print(f"skipped: {DATA} is not here (the real footage lives beside the project)")
        return 0
    from jcmm_viz.clip import load_clip
    from jcmm_viz.config import ConfigError, parse_overrides, preset
    from jcmm_viz.pipeline import run, timed_background_pass

    try:
        changes = {"A": parse_overrides(args.a), "B": parse_overrides(args.b)}
    except ConfigError as exc:
        parser.error(str(exc))
    clip = load_clip(DATA / "demo.json")
    configs = {
        side: preset("robust", **{"particles": 200, **change, "seed": 0})
        for side, change in changes.items()
    }
    backgrounds, kept, _ = timed_background_pass(clip, configs["A"], keep=(0, FRAMES))
    run(clip, configs["A"], stop=5, backgrounds=backgrounds)  # numba's kernels loaded
    times: dict[str, list[float]] = {"A": [], "B": []}
    for _ in range(args.pairs):
        for side, config in configs.items():
            result = run(
                clip, config, stop=FRAMES, backgrounds=backgrounds, kept=kept, level_frames=True
            )
            times[side].append(float(np.median(result.tracking_ms)))
    for side, change in changes.items():
        shown = " ".join(f"{k}={v}" for k, v in change.items()) or "the defaults"
        runs = " ".join(f"{t:.1f}" for t in times[side])
        print(f"{side} ({shown}): {runs} ms a frame; median {np.median(times[side]):.1f}")
    ratio = np.median(times["B"]) / np.median(times["A"])
    print(f"B / A: {ratio:.3f} ({args.pairs} pairs, four views, N=200, frames 0-{FRAMES - 1})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
