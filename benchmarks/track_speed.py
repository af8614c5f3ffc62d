"""Tracking speed: ms per frame of JCMMPF (N = 50..200) and SPF (N = 50, 100), like Table 2.

Renders one synthetic clip (796 frames, ``frontal`` seed 0, like the paper's sequence) into a
temporary directory, then in the same process, ``--repeats`` times (each a fresh
``pipeline.run``, the configurations interleaved), tracks it with every configuration and
prints, per configuration, the median over the repeats of

* ``end-to-end``: the run's wall time / frames (decode + track + metrics, setup included);
* ``tracking``: the run's median per-frame time of getting the next event: the tracker's
  step and the wait for the decoded frame (``RunResult.ms_per_frame["tracking"]``; with the
  default read-ahead the frame is decoded meanwhile in a background thread, in line it is
  decoded here);
* ``cpu``: this process's CPU time (``time.process_time``, all its threads) of the run /
  frames: it moves less than the wall times when other processes share the cores (the load
  average at the start and the end is printed too), but counts every thread, so it can
  exceed the wall time when numpy's BLAS works on both cores (SPF's large products);

with the particles the paper counts (K*N for JCMMPF, N^K combinations for SPF, K the tracked
joints). The video is also decoded alone (iterating ``clip.frames()``, in line) over the same
frames, to give the ratio tracking / decode.

SPF is slow (N^K rectangles per frame), so it runs on the first ``--frames`` frames only
(default 100); the output says so.

JCMMPF at N=200 also runs, in the same repeats, in two variants of the defaults, to show what
each of the two choices behind its speed is worth: ``decode in line`` (``read_ahead=0``: the
frame is decoded in the tracker's thread, not ahead of it in a background thread) and
``shared kernel`` (its 200 rectangles shared among numba's threads,
``PARALLEL_MIN_RECTANGLES = 32``, instead of scored in the tracker's thread while the other
core decodes).

    python benchmarks/track_speed.py                       # robust, 3 repeats
    python benchmarks/track_speed.py --preset paper --repeats 5 --frames 200
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

JCMM_N = (50, 100, 150, 200)
SPF_N = (50, 100)
#: The paper's Table 2 (ms per frame, dual-core 1.8 GHz, Visual Studio .NET 2003).
#: JCMMPF N=200 variants run beside the defaults (see the docstring).
VARIANTS = ("decode in line", "shared kernel")
PAPER_MS = {("jcmm", 50): 878, ("jcmm", 100): 1882, ("jcmm", 150): 2066, ("jcmm", 200): 3029,
            ("spf", 50): 2830, ("spf", 100): 5253}  # fmt: skip


def decode_ms(clip, stop: int) -> tuple[float, float]:
    """``(median ms per frame, mean ms per frame)`` to decode frames ``[0, stop)``."""
    per: list[float] = []
    t0 = time.perf_counter()
    frames = clip.frames(0, stop)
    while True:
        tick = time.perf_counter()
        item = next(frames, None)
        if item is None:
            break
        per.append(1000.0 * (time.perf_counter() - tick))
    total = 1000.0 * (time.perf_counter() - t0)
    return statistics.median(per), total / max(len(per), 1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", choices=["paper", "robust"], default="robust")
    parser.add_argument("--repeats", "-r", type=int, default=3, help="Fresh runs each (3).")
    parser.add_argument("--clip-frames", type=int, default=796, help="Frames rendered (796).")
    parser.add_argument(
        "--frames", type=int, default=100, help="SPF tracks only the first M frames (100)."
    )
    parser.add_argument("--seed", type=int, default=0, help="Tracker seed (0).")
    parser.add_argument("--keep", type=Path, help="Render the clip here and keep it.")
    args = parser.parse_args(argv)

    import numpy as np

    from jcmm_viz import likelihood
    from jcmm_viz.clip import load_clip
    from jcmm_viz.config import preset
    from jcmm_viz.pipeline import READ_AHEAD, run
    from jcmm_viz.synth import write_clip

    with tempfile.TemporaryDirectory(prefix="track_speed_") as tmp:
        out = args.keep if args.keep is not None else Path(tmp)
        t0 = time.perf_counter()
        video, _ = write_clip(out, frames=args.clip_frames, seed=0, motion="frontal", name="speed")
        t_render = time.perf_counter() - t0
        clip = load_clip(video)
        spf_stop = min(args.frames, clip.frame_count)
        configs = (
            [("jcmm", n, clip.frame_count, "") for n in JCMM_N]
            + [("jcmm", 200, clip.frame_count, v) for v in VARIANTS]
            + [("spf", n, spf_stop, "") for n in SPF_N]
        )
        sk = clip.skeleton
        shared = likelihood.PARALLEL_MIN_RECTANGLES
        for algorithm in ("jcmm", "spf"):  # warm up: numba's disk cache, lookup tables
            run(clip, preset(args.preset, algorithm=algorithm, particles=10), stop=5)
        k = sum(
            1
            for j in range(len(sk.joints))
            if sk.parents[j] != -1 or preset(args.preset).track_root
        )

        end_to_end: dict[tuple, list[float]] = {c: [] for c in configs}
        tracking: dict[tuple, list[float]] = {c: [] for c in configs}
        decode: dict[int, list[tuple[float, float]]] = {clip.frame_count: [], spf_stop: []}
        wrist: dict[tuple, list[float]] = {c: [] for c in configs}
        cpu: dict[tuple, list[float]] = {c: [] for c in configs}
        load_start = os.getloadavg()
        t_bench = time.perf_counter()
        for _ in range(args.repeats):
            for stop in decode:
                decode[stop].append(decode_ms(clip, stop))
            for c in configs:
                algorithm, n, stop, variant = c
                config = preset(args.preset, algorithm=algorithm, particles=n, seed=args.seed)
                likelihood.PARALLEL_MIN_RECTANGLES = 32 if variant == "shared kernel" else shared
                read_ahead = 0 if variant == "decode in line" else READ_AHEAD
                cpu0 = time.process_time()
                result = run(clip, config, stop=stop, read_ahead=read_ahead)
                cpu[c].append(1000.0 * (time.process_time() - cpu0) / result.frames)
                ms = result.ms_per_frame
                end_to_end[c].append(ms["total"])
                tracking[c].append(ms["tracking"])
                wrist[c].append(result.metrics.summary()["right_wrist"].mean_3d)
        t_bench = time.perf_counter() - t_bench
        load_end = os.getloadavg()

    dec = {s: statistics.median(m for m, _ in v) for s, v in decode.items()}
    dec_mean = {s: statistics.median(m for _, m in v) for s, v in decode.items()}
    print(
        f"# Tracking speed: preset {args.preset}, {args.repeats} repeats (median shown), "
        f"clip frontal seed 0, {clip.frame_count} frames 640x480 MJPG (rendered in "
        f"{t_render:.0f} s); K = {k} tracked joints"
    )
    print(
        f"# SPF tracks only the first {spf_stop} frames (--frames); JCMMPF all "
        f"{clip.frame_count}. python {sys.version.split()[0]}, numpy {np.__version__}, "
        f"{os.cpu_count()} CPUs, benchmark {t_bench:.0f} s; load average (1 min) "
        f"{load_start[0]:.1f} at the start, {load_end[0]:.1f} at the end"
    )
    print(
        f"# decode alone: {dec[clip.frame_count]:.2f} ms/frame median "
        f"({dec_mean[clip.frame_count]:.2f} mean) over {clip.frame_count} frames; "
        f"{dec[spf_stop]:.2f} ms/frame median over the first {spf_stop}"
    )
    print()
    print(
        "| algorithm | N | particles | frames | end-to-end ms/frame | tracking ms/frame "
        "| tracking / decode | cpu ms/frame | wrist mean 3D mm "
        "| paper Table 2 ms |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    lines = []
    for c in configs:
        algorithm, n, stop, variant = c
        particles = f"K*N = {k * n}" if algorithm == "jcmm" else f"N^K = {n**k}"
        e2e = statistics.median(end_to_end[c])
        trk = statistics.median(tracking[c])
        d = dec[stop]
        w = statistics.median(wrist[c])
        cp = statistics.median(cpu[c])
        name = ("JCMMPF" if algorithm == "jcmm" else "SPF") + (f" ({variant})" if variant else "")
        print(
            f"| {name} | {n} | {particles} | {stop} | {e2e:.1f} | {trk:.1f} | {trk / d:.1f}x "
            f"| {cp:.1f} | {w:.0f} | {PAPER_MS[(algorithm, n)]} |"
        )
        runs = " ".join(f"{v:.1f}" for v in end_to_end[c])
        cpus = " ".join(f"{v:.1f}" for v in cpu[c])
        lines.append(
            f"{name} N={n} frames={stop}: end_to_end={e2e:.2f} tracking={trk:.2f} "
            f"decode={d:.2f} ratio={trk / d:.2f} cpu={cp:.2f} "
            f"(per repeat: end-to-end {runs}; cpu {cpus})"
        )
    print()
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
