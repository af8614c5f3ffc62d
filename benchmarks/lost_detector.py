"""How well the lost-frame detector (``jcmm_viz.lost``) agrees with the ground truth.

Renders the frontal clips (``jcmm_viz.synth.write_clip``, 100 frames, seeds 1-6) into a
temporary directory, tracks them and the bundled ``recordings/sample.avi`` with each preset at
N = 100, and counts, over every tracked joint and frame after the start, the frames the
detector flagged against the frames whose 3D error is over ``metrics.LOST_THRESHOLD_MM``
(100 mm). The detector never sees the ground truth; the error is only read here, to score it.

    python benchmarks/lost_detector.py                 # frontal 1-6 + sample, both presets
    python benchmarks/lost_detector.py --mixed 1,2     # also mixed-motion clips (occlusions)
    python benchmarks/lost_detector.py --dark          # also a clip whose video goes black

Prints one line per (clips, configuration): ``flagged/error>100`` (true positives),
``flagged/error<100`` (false positives), and the reasons that fired.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CONFIGS = {
    "robust": dict(preset="robust"),
    "paper": dict(preset="paper"),
    "robust, tracked root": dict(preset="robust", track_root=True),
    "paper, tracked root": dict(preset="paper", track_root=True),
    "robust SPF N=20": dict(preset="robust", algorithm="spf", particles=20),
}


def score(job: tuple[str, str, str, int]) -> tuple[str, str, Counter]:
    """Track one clip with one configuration; count TP/FP/FN/TN and the reasons."""
    group, path, name, particles = job
    from jcmm_viz.clip import load_clip
    from jcmm_viz.config import preset
    from jcmm_viz.lost import LostDetector
    from jcmm_viz.metrics import LOST_THRESHOLD_MM
    from jcmm_viz.pipeline import run

    options = dict(CONFIGS[name])
    config = preset(options.pop("preset"), **{"particles": particles, **options})
    clip = load_clip(path)
    detector = LostDetector(config)
    counts: Counter = Counter()

    def observer(event, image):
        verdict = detector(event)
        if event.frame == detector.start_frame or event.ground_truth is None:
            return
        for step, v in zip(event.joints, verdict.joints, strict=True):
            if step.n_particles == 0:
                continue
            error = float(np.linalg.norm(step.estimate - event.ground_truth[step.joint]))
            if not np.isfinite(error):
                continue
            bad = error > LOST_THRESHOLD_MM
            counts[("TP" if v.lost else "FN") if bad else ("FP" if v.lost else "TN")] += 1
            for r in v.reasons:
                counts["reason " + r] += 1

    run(clip, config, observers=[observer], lost=detector)
    return group, name, counts


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1,2,3,4,5,6", help="frontal seeds (100 frames)")
    parser.add_argument("--mixed", default="", help="also mixed-motion seeds, e.g. 1,2")
    parser.add_argument("--dark", action="store_true", help="also a clip black from frame 10")
    parser.add_argument("--particles", "-n", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)

    from jcmm_viz.synth import black_out, write_clip

    with tempfile.TemporaryDirectory() as tmp:
        clips: list[tuple[str, str]] = [
            ("frontal 1-6 + sample", str(ROOT / "recordings/sample.avi"))
        ]
        for s in filter(None, args.seeds.split(",")):
            video, _ = write_clip(tmp, frames=100, seed=int(s), motion="frontal", name=f"f{s}")
            clips.append(("frontal 1-6 + sample", str(video)))
        for s in filter(None, args.mixed.split(",")):
            video, _ = write_clip(tmp, frames=100, seed=int(s), motion="mixed", name=f"m{s}")
            clips.append(("mixed", str(video)))
        if args.dark:
            video, _ = write_clip(tmp, frames=40, seed=2, motion="frontal", name="dark")
            black_out(video, 10)
            clips.append(("dark from frame 10", str(video)))
        jobs = [(g, p, name, args.particles) for g, p in clips for name in CONFIGS]
        with ProcessPoolExecutor(args.jobs) as pool:
            results = list(pool.map(score, jobs))

    totals: dict[tuple[str, str], Counter] = {}
    for group, name, counts in results:
        totals.setdefault((group, name), Counter()).update(counts)
    print(
        "| clips | configuration | flagged / error > 100 mm | flagged / error < 100 mm | reasons |"
    )
    print("|---|---|---:|---:|---|")
    for (group, name), c in totals.items():
        bad, good = c["TP"] + c["FN"], c["FP"] + c["TN"]
        reasons = ", ".join(f"{k[7:]} {v}" for k, v in sorted(c.items()) if k.startswith("reason "))
        print(f"| {group} | {name} | {c['TP']} / {bad} | {c['FP']} / {good} | {reasons or '-'} |")


if __name__ == "__main__":
    main()
