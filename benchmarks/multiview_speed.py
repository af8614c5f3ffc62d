"""Time per frame with 1, 2 and 3 views of one rendered clip (JCMMPF, robust, N=200).

Renders a 3-view clip (``jcmm-viz synth --views 3``), then tracks it with its first 1, 2 and 3
views, round by round (1, 2, 3, 1, 2, 3, ...) so that a slow spell of the machine hits every
view count alike, and prints the median ms per frame end to end (decoding included; the
views decode in parallel threads) and each count's ratio to one view, measured in the same
run. The issue's goal: 3 views at most 3.5x one view.

    python benchmarks/multiview_speed.py [--frames 200] [--particles 200] [--repeats 3]
    python benchmarks/multiview_speed.py --set multi_view_arm_height=10
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--particles", "-n", type=int, default=200)
    parser.add_argument("--repeats", "-r", type=int, default=3)
    parser.add_argument("--views", default="1,2,3")
    parser.add_argument(
        "--set", action="append", default=[], metavar="FIELD=VALUE",
        help="Change a knob of the robust preset, e.g. multi_view_arm_height=10.",
    )  # fmt: skip
    args = parser.parse_args(argv)
    from jcmm_viz.config import ConfigError, parse_overrides

    try:
        changes = parse_overrides(args.set)
    except ConfigError as exc:
        parser.error(f"--set {exc}")
    counts = [int(v) for v in args.views.split(",")]

    from jcmm_viz.clip import load_clip
    from jcmm_viz.config import preset
    from jcmm_viz.pipeline import run
    from jcmm_viz.synth import write_clip

    with tempfile.TemporaryDirectory(prefix="multiview_speed_") as tmp:
        _, sidecar = write_clip(
            Path(tmp), frames=args.frames, seed=1, motion="frontal", views=max(counts)
        )
        full = load_clip(sidecar)
        clips = {k: full.with_views([v.name for v in full.views[:k]]) for k in counts}
        config = preset("robust", particles=args.particles, **changes)
        for clip in clips.values():  # warm-up: numba's compiled kernels, the file cache
            run(clip, config, stop=3)
        times: dict[int, list[float]] = {k: [] for k in counts}
        for _ in range(args.repeats):
            for k, clip in clips.items():
                t0 = time.perf_counter()
                result = run(clip, config)
                times[k].append(1000.0 * (time.perf_counter() - t0) / result.frames)
    base = statistics.median(times[counts[0]])
    print(f"JCMMPF robust N={args.particles}, {args.frames} frames, {args.repeats} repeats")
    print("| views | ms per frame (median) | repeats | ratio to one view |")
    print("|---|---|---|---|")
    for k in counts:
        median = statistics.median(times[k])
        each = " ".join(f"{t:.2f}" for t in times[k])
        print(f"| {k} | {median:.2f} | {each} | {median / base:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
