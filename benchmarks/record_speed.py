"""What recording costs: ms per frame of tracking alone vs tracking + recording, and the size.

Renders a synthetic clip (796 frames by default, like the paper's sequences) into a temporary
directory with ``jcmm_viz.synth.write_clip``, then in the same process runs ``pipeline.run``
without and with a :class:`jcmm_viz.recording.Recorder` (``--repeats`` times each,
alternating) and prints the median wall time per frame of each, the difference, and the size
of the ``.rrd`` with and without the video. The recorder's time includes opening the file,
the static logging, the summary and closing (flush + footer + rename), not only the observer.

    python benchmarks/record_speed.py                # 796 frames, N=200, 3 repeats
    python benchmarks/record_speed.py --frames 200 --particles 100 --keep out/
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path


def peak_rss_mib() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=796)
    parser.add_argument("--particles", "-n", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--algorithm", choices=["jcmm", "spf"], default="jcmm")
    parser.add_argument("--keep", type=Path, help="Render the clip and keep the recordings here.")
    args = parser.parse_args(argv)

    from jcmm_viz.clip import load_clip
    from jcmm_viz.config import preset
    from jcmm_viz.pipeline import run
    from jcmm_viz.recording import Recorder
    from jcmm_viz.synth import write_clip

    with tempfile.TemporaryDirectory(prefix="record_speed_") as tmp:
        out = args.keep if args.keep is not None else Path(tmp)
        t0 = time.perf_counter()
        video, _ = write_clip(out, frames=args.frames, seed=args.seed, name="bench")
        print(f"rendered {args.frames} frames in {time.perf_counter() - t0:.1f} s: {video}")
        clip = load_clip(video)
        config = preset(
            "robust", particles=args.particles, algorithm=args.algorithm, seed=args.seed
        )
        run(clip, config, stop=min(5, clip.frame_count))  # warm up (numba, caches)

        cpu: dict[str, list[float]] = {"plain": [], "video": [], "novideo": []}

        def plain() -> float:
            t, c = time.perf_counter(), time.process_time()
            result = run(clip, config)
            cpu["plain"].append((time.process_time() - c) / result.frames)
            return (time.perf_counter() - t) / result.frames

        own: dict[bool, list[float]] = {True: [], False: []}

        def recorded(path: Path, video_on: bool) -> float:
            spent = 0.0
            t, c = time.perf_counter(), time.process_time()
            recorder = Recorder(
                path, clip, config, video=video_on, command="benchmarks/record_speed.py"
            )
            spent += time.perf_counter() - t

            def timed(event, image):
                nonlocal spent
                tick = time.perf_counter()
                recorder(event, image)
                spent += time.perf_counter() - tick

            with recorder:
                result = run(clip, config, observers=[timed])
                tick = time.perf_counter()
                recorder.finish(result)
            spent += time.perf_counter() - tick  # finish + close (flush, footer, rename)
            own[video_on].append(spent / result.frames)
            cpu["video" if video_on else "novideo"].append(
                (time.process_time() - c) / result.frames
            )
            return (time.perf_counter() - t) / result.frames

        rrd = out / "bench.rrd"
        rrd_nv = out / "bench-novideo.rrd"
        base, rec_v, rec_nv = [], [], []
        for i in range(args.repeats):
            base.append(plain())
            rec_v.append(recorded(rrd, True))
            rec_nv.append(recorded(rrd_nv, False))
            print(
                f"  repeat {i + 1}: tracking {1e3 * base[-1]:.2f}, +recording {1e3 * rec_v[-1]:.2f}, "
                f"+recording --no-video {1e3 * rec_nv[-1]:.2f} ms/frame",
                flush=True,
            )
        b, v, nv = (1e3 * statistics.median(x) for x in (base, rec_v, rec_nv))
        mib = 1024 * 1024
        print(
            f"clip: {args.frames} frames {clip.camera.image_size[0]}x{clip.camera.image_size[1]}, "
            f"{args.algorithm} N={args.particles}, median of {args.repeats}"
        )
        print(f"tracking alone:            {b:7.2f} ms/frame")
        print(f"tracking + recording:      {v:7.2f} ms/frame  (+{v - b:.2f})")
        print(f"tracking + rec --no-video: {nv:7.2f} ms/frame  (+{nv - b:.2f})")
        ov, onv = (1e3 * statistics.median(own[k]) for k in (True, False))
        print(f"recorder's own time:       {ov:7.2f} ms/frame with video, {onv:.2f} without")
        print("  (JPEG encoding runs on a worker thread: only the wall-time difference shows it)")
        cb, cv, cnv = (1e3 * statistics.median(cpu[k]) for k in ("plain", "video", "novideo"))
        print(
            f"CPU time (all threads):    {cb:7.2f} ms/frame tracking, +{cv - cb:.2f} recording, "
            f"+{cnv - cb:.2f} --no-video"
        )
        print(f"peak RSS of this process:  {peak_rss_mib():7.0f} MiB")
        print(
            f".rrd size: {rrd.stat().st_size / mib:.1f} MiB with video, "
            f"{rrd_nv.stat().st_size / mib:.1f} MiB without"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
