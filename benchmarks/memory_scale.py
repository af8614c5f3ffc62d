"""Peak memory of ``jcmm-viz CLIP`` against the clip's length: the recording streams to disk.

Renders two synthetic clips (``frontal`` motion, seed 0): ``--frames`` frames (796, the
paper's sequence length) and ``--scale`` times as many (7960), then runs the main command
on each in a fresh process (``python -m jcmm_viz.cli.main CLIP -n N -o OUT.rrd``: tracking
plus the full recording, video included) ``--repeats`` times, and prints per clip the median
of the child's peak resident set size (``ru_maxrss`` from ``os.wait4``), its wall time per
frame, and the size of the ``.rrd``; then the growth of the peak from the short clip to the
long one, which the issue bounds at 10%.

    python benchmarks/memory_scale.py                       # 796 and 7960 frames, N=200
    python benchmarks/memory_scale.py --frames 200 --scale 4 --keep /tmp/mem
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run_main(video: Path, out: Path, particles: int) -> tuple[float, float]:
    """``(peak RSS MiB, wall seconds)`` of one ``jcmm-viz VIDEO`` in a child process."""
    cmd = [sys.executable, "-m", "jcmm_viz.cli.main", str(video), "-n", str(particles)]
    cmd += ["-o", str(out)]
    # stderr to a file, not a pipe: the child could fill a pipe nobody reads until it exits.
    with tempfile.TemporaryFile() as errors:
        t0 = time.perf_counter()
        child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=errors)
        _, status, usage = os.wait4(child.pid, 0)
        wall = time.perf_counter() - t0
        child.returncode = os.waitstatus_to_exitcode(status)
        if child.returncode != 0:
            errors.seek(0)
            message = errors.read().decode(errors="replace").strip()
            raise SystemExit(f"{' '.join(cmd)} exited {child.returncode}: {message}")
    return usage.ru_maxrss / 1024.0, wall  # ru_maxrss is in KiB on Linux


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=796, help="The short clip (796).")
    parser.add_argument("--scale", type=int, default=10, help="The long clip's factor (10).")
    parser.add_argument("--particles", "-n", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=2, help="Fresh processes per clip (2).")
    parser.add_argument("--keep", type=Path, help="Render the clips and keep the recordings here.")
    args = parser.parse_args(argv)

    from jcmm_viz.synth import write_clip

    with tempfile.TemporaryDirectory(prefix="memory_scale_") as tmp:
        out = args.keep if args.keep is not None else Path(tmp)
        lengths = (args.frames, args.frames * args.scale)
        videos = {}
        for frames in lengths:
            t0 = time.perf_counter()
            videos[frames], _ = write_clip(
                out, frames=frames, seed=0, motion="frontal", name=f"mem{frames}"
            )
            print(f"rendered {frames} frames in {time.perf_counter() - t0:.0f} s", flush=True)
        run_main(videos[lengths[0]], out / "warmup.rrd", args.particles)  # numba's disk cache
        peaks: dict[int, list[float]] = {f: [] for f in lengths}
        walls: dict[int, list[float]] = {f: [] for f in lengths}
        sizes: dict[int, float] = {}
        for _ in range(args.repeats):
            for frames in lengths:
                rrd = out / f"mem{frames}.rrd"
                peak, wall = run_main(videos[frames], rrd, args.particles)
                peaks[frames].append(peak)
                walls[frames].append(wall)
                sizes[frames] = rrd.stat().st_size / 2**20
                print(f"  {frames} frames: peak RSS {peak:.0f} MiB, {wall:.1f} s", flush=True)

    print()
    print(
        f"# jcmm-viz CLIP -n {args.particles} (tracking + full recording with video), "
        f"median of {args.repeats} fresh processes; python {sys.version.split()[0]}, "
        f"{os.cpu_count()} CPUs"
    )
    print()
    print("| frames | peak RSS (MiB) | wall ms/frame (whole command) | .rrd (MiB) |")
    print("|---|---|---|---|")
    for frames in lengths:
        peak = statistics.median(peaks[frames])
        ms = 1000.0 * statistics.median(walls[frames]) / frames
        print(f"| {frames} | {peak:.0f} | {ms:.1f} | {sizes[frames]:.1f} |")
    short, long = (statistics.median(peaks[f]) for f in lengths)
    print()
    print(
        f"peak RSS growth from {lengths[0]} to {lengths[1]} frames: {100 * (long / short - 1):+.1f}%"
        f" (goal: within 10%)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
