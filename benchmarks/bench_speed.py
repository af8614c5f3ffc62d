"""Speed of the tracker: ms per frame of JCMMPF and SPF against N, and the decode alone.

Renders (or reuses) a synthetic clip (``frontal``, seed 0, 200 frames by default) and, in this
process, after one warm-up run per configuration, tracks it ``--repeats`` times with every
configuration, the configurations interleaved within a repeat. Per configuration it prints
the median over the repeats of

* ``step``: the median per-frame time of the tracker's step and the wait for its frame, decoded
  ahead in a background thread (``ms_per_frame["tracking"]``; before the read-ahead, at
  84da093, the frame was decoded in line, inside this time);
* ``e2e``: the run's wall time / frames: decode, tracking and metrics, setup included (the
  frame-0 appearance model), no recording;
* ``cpu``: this process's CPU time of the run / frames (``time.process_time``), which moves
  less than the wall times when other processes share the cores;
* ``decode``: decoding the same frames alone (``clip.frames()``), measured right after the
  run, and the ratios ``e2e / decode`` and ``step / decode``.

SPF runs on the first ``--spf-frames`` frames only (N^K rectangles per frame). The load
average is printed before and after: on a shared machine, read the cpu column.

    python benchmarks/bench_speed.py                      # both presets, 3 repeats
    python benchmarks/bench_speed.py --preset robust --particles 200 --repeats 5
    python benchmarks/bench_speed.py --clip recordings/sample.avi --spf-particles 50,200
    python benchmarks/bench_speed.py --set child_lookahead=0     # a knob fixed for every run

To compare with an older commit, run the same script against a worktree of it:
``git worktree add /tmp/old <commit>; PYTHONPATH=/tmp/old python benchmarks/bench_speed.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from jcmm_viz.clip import load_clip
from jcmm_viz.config import ConfigError, parse_overrides, preset
from jcmm_viz.pipeline import run


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v.strip()]


def decode_ms(clip, stop: int) -> float:
    t0 = time.perf_counter()
    count = sum(1 for _ in clip.frames(0, stop))
    return 1000.0 * (time.perf_counter() - t0) / max(count, 1)


def measure(clip, config, stop: int) -> dict:
    c0 = time.process_time()
    result = run(clip, config, stop=stop)
    cpu = 1000.0 * (time.process_time() - c0) / result.frames
    ms = result.ms_per_frame
    wrist = result.metrics.summary().get(clip.skeleton.joints[-1])
    return {
        "step": ms["tracking"],
        "e2e": ms["total"],
        "cpu": cpu,
        "decode": decode_ms(clip, stop),
        "frames": result.frames,
        "wrist_mean_3d": wrist.mean_3d if wrist else float("nan"),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clip", type=Path, help="a clip (default: render frontal seed 0)")
    parser.add_argument("--frames", type=int, default=200, help="frames to render / track")
    parser.add_argument("--preset", choices=["paper", "robust", "both"], default="both")
    parser.add_argument("--particles", type=_ints, default=[50, 100, 150, 200])
    parser.add_argument("--spf-particles", type=_ints, default=[50, 100, 150, 200])
    parser.add_argument("--spf-frames", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path, help="write the medians here")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a config field in every setting (e.g. child_lookahead=0)",
    )
    args = parser.parse_args(argv)

    tmp = None
    if args.clip is None:
        from jcmm_viz.synth import write_clip

        tmp = tempfile.TemporaryDirectory(prefix="bench_speed_")
        args.clip, _ = write_clip(tmp.name, frames=args.frames, seed=0, motion="frontal")
    clip = load_clip(args.clip)
    stop = min(args.frames, clip.frame_count)
    presets = ["paper", "robust"] if args.preset == "both" else [args.preset]
    try:
        overrides = parse_overrides(args.set)
    except ConfigError as exc:
        parser.error(f"--set {exc}")

    def config(name, alg, n):
        return preset(name, particles=n, algorithm=alg).replace(**overrides)

    settings = []
    for name in presets:
        settings += [(name, "jcmm", n, stop) for n in args.particles]
        settings += [(name, "spf", n, min(args.spf_frames, stop)) for n in args.spf_particles]
    print(
        f"clip {args.clip} ({stop} frames), nproc {os.cpu_count()}, "
        f"load {os.getloadavg()[0]:.2f}, overrides {overrides}",
        flush=True,
    )
    for name, alg, n, frames in settings:  # warm-up: numba cache load, first-touch allocations
        run(clip, config(name, alg, n), stop=min(3, frames))
    samples: dict[tuple, list[dict]] = {s: [] for s in settings}
    for _ in range(args.repeats):
        for s in settings:
            name, alg, n, frames = s
            samples[s].append(measure(clip, config(name, alg, n), frames))
    print(f"load after {os.getloadavg()[0]:.2f}; medians over {args.repeats} repeats\n")
    header = (
        "| preset | algorithm | N | particles | frames | step ms | e2e ms | cpu ms | "
        "decode ms | e2e/decode | step/decode | wrist 3D mm |"
    )
    print(header)
    print("|---" * 12 + "|")
    rows = []
    for s in settings:
        name, alg, n, frames = s
        med = {k: statistics.median(r[k] for r in samples[s]) for k in samples[s][0]}
        k = sum(1 for p in clip.skeleton.parents if p >= 0)  # tracked joints (root held)
        count = k * n if alg == "jcmm" else n**k
        row = {"preset": name, "algorithm": alg, "N": n, "particles": count, **med}
        rows.append(row)
        print(
            f"| {name} | {alg} | {n} | {count} | {frames} | {med['step']:.2f} | {med['e2e']:.2f} "
            f"| {med['cpu']:.2f} | {med['decode']:.2f} | {med['e2e'] / med['decode']:.1f} | "
            f"{med['step'] / med['decode']:.1f} | {med['wrist_mean_3d']:.1f} |"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
