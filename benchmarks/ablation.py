"""Ablation of the robust preset: what each departure from the paper buys.

Renders synthetic clips (``jcmm_viz.synth.write_clip``) into a temporary directory, then tracks
each one with ``paper``, ``robust``, and, for every switch of ``config.ROBUST_SWITCHES``,
``robust`` with that one switch set back to the paper's value. ``score`` and
``likelihood_lambda`` are one switch: lambda 0.03 is the log-odds scale (a sum over pixels)
and would flatten the Bhattacharyya score (``exp(-0.03 (1 - BC))`` is ~1 everywhere), while
the paper's lambda 20 on a log-odds sum would be a near-delta; so the revert sets both.

Prints a markdown table (rows: configurations; columns: per clip ``wrist mean 3D mm / wrist
px / elbow mean 3D mm / wrist lost %`` and their mean over the clips) and one plain line of
numbers per configuration. Metrics exclude the start frame; "lost" is a 3D error over
``metrics.LOST_THRESHOLD_MM``.

    python benchmarks/ablation.py                     # 5 clips x 150 frames, N=100, 2 jobs
    python benchmarks/ablation.py --frames 300 --particles 200 --jobs 2 --seed 1
    python benchmarks/ablation.py --clips frontal:0,fast:3 --add-one
    python benchmarks/ablation.py --set child_lookahead=1     # around a modified robust

``--add-one`` also runs ``paper`` with each switch alone turned to the robust value.
``--set FIELD=VALUE`` (repeatable) changes the ``robust`` baseline itself: the ``robust`` row
and every reverted row are built on it (a switch it sets to the paper's value drops out).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

DEFAULT_CLIPS = "frontal:0,frontal:1,frontal:2,mixed:0,depth:0"

#: Switches that must move together: the first field names the group.
GROUPS: tuple[tuple[str, ...], ...] = (("score", "likelihood_lambda"),)


def switch_groups(switches: tuple[str, ...]) -> list[tuple[str, ...]]:
    """ROBUST_SWITCHES folded into the groups that must be reverted together."""
    out: list[tuple[str, ...]] = []
    seen: set[str] = set()
    for name in switches:
        if name in seen:
            continue
        group = next((g for g in GROUPS if name in g), (name,))
        group = tuple(f for f in group if f in switches)
        seen.update(group)
        out.append(group)
    return out


def _value(v) -> str:
    if isinstance(v, bool):
        return "on" if v else "off"
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def parse_set(items: list[str]) -> dict:
    """``FIELD=VALUE`` strings -> TrackerConfig overrides, typed like the field
    (:func:`jcmm_viz.config.parse_overrides`)."""
    from jcmm_viz.config import ConfigError, parse_overrides

    try:
        return parse_overrides(items)
    except ConfigError as exc:
        raise SystemExit(f"--set {exc}") from None


def configurations(add_one: bool, base: dict | None = None) -> list[tuple[str, str, dict]]:
    """``(label, base preset, overrides)`` for every row of the table; ``base`` modifies
    the robust baseline."""
    from jcmm_viz.config import PRESETS, ROBUST_SWITCHES

    base = dict(base or {})
    paper, robust = PRESETS["paper"], PRESETS["robust"].replace(**base)
    name = "robust"
    if base:
        name += " (" + ", ".join(f"{f}={_value(v)}" for f, v in base.items()) + ")"
    rows = [("paper", "paper", {}), (name, "robust", base)]
    groups = switch_groups(ROBUST_SWITCHES)
    for group in groups:
        changes = {f: getattr(paper, f) for f in group}
        if all(getattr(robust, f) == v for f, v in changes.items()):
            continue  # --set already put it at the paper's value
        label = name + ", " + " + ".join(f"{f}={_value(v)}" for f, v in changes.items())
        rows.append((label, "robust", {**base, **changes}))
    if add_one:
        for group in groups:
            changes = {f: getattr(robust, f) for f in group}
            label = "paper, " + " + ".join(f"{f}={_value(v)}" for f, v in changes.items())
            rows.append((label, "paper", changes))
    return rows


def _render(job: tuple[str, str, int, int]) -> tuple[str, str, float]:
    from jcmm_viz.synth import write_clip

    out, motion, seed, frames = job
    t0 = time.perf_counter()
    name = f"{motion}-{seed}"
    video, _ = write_clip(out, frames=frames, seed=seed, motion=motion, name=name)
    return name, str(video), time.perf_counter() - t0


def _track(job: tuple[int, str, str, str, dict, int, int]) -> tuple[int, str, dict]:
    from jcmm_viz.clip import load_clip
    from jcmm_viz.config import preset
    from jcmm_viz.pipeline import run

    row, clip_name, video, base, overrides, particles, seed = job
    clip = load_clip(video)
    config = preset(base, particles=particles, seed=seed).replace(**overrides)
    fallbacks = 0

    def count(event, image) -> None:
        nonlocal fallbacks
        fallbacks += bool(event.any_fallback)

    result = run(clip, config, observers=[count])
    s = result.metrics.summary()
    wrist, elbow = s["right_wrist"], s["right_elbow"]
    return (
        row,
        clip_name,
        {
            "wrist_3d": wrist.mean_3d,
            "wrist_px": wrist.mean_px,
            "elbow_3d": elbow.mean_3d,
            "wrist_lost": 100.0 * wrist.lost_fraction,
            "wrist_max": wrist.max_3d,
            "fallback_frames": fallbacks,
            "ms": result.ms_per_frame["total"],
        },
    )


def _cell(m: dict) -> str:
    return (
        f"{m['wrist_3d']:.0f} / {m['wrist_px']:.1f} / {m['elbow_3d']:.0f} / {m['wrist_lost']:.0f}%"
    )


def _mean(ms: list[dict]) -> dict:
    return {k: sum(m[k] for m in ms) / len(ms) for k in ms[0]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150, help="Frames per clip (150).")
    parser.add_argument("--particles", "-n", type=int, default=100, help="N per joint (100).")
    parser.add_argument("--jobs", "-j", type=int, default=2, help="Worker processes (2).")
    parser.add_argument("--seed", type=int, default=0, help="The tracker's seed (0).")
    parser.add_argument(
        "--clips", default=DEFAULT_CLIPS, help=f"motion:seed,... (default {DEFAULT_CLIPS})."
    )
    parser.add_argument(
        "--add-one", action="store_true", help="Also run paper + each switch alone."
    )
    parser.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="Change the robust baseline (repeatable), e.g. child_lookahead=1.",
    )
    parser.add_argument("--keep", type=Path, help="Render the clips here and keep them.")
    args = parser.parse_args(argv)

    import numpy as np

    from jcmm_viz.metrics import LOST_THRESHOLD_MM

    clips = []
    for item in args.clips.split(","):
        motion, _, seed = item.strip().partition(":")
        clips.append((motion, int(seed or 0)))
    rows = configurations(args.add_one, parse_set(args.sets))

    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="ablation_") as tmp:
        out = str(args.keep if args.keep is not None else Path(tmp))
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            rendered = list(pool.map(_render, [(out, m, s, args.frames) for m, s in clips]))
            t_render = time.perf_counter() - t_start
            jobs = [
                (r, name, video, base, overrides, args.particles, args.seed)
                for r, (_, base, overrides) in enumerate(rows)
                for name, video, _ in rendered
            ]
            results: dict[tuple[int, str], dict] = {}
            for row, name, metrics in pool.map(_track, jobs):
                results[(row, name)] = metrics
    t_total = time.perf_counter() - t_start

    names = [name for name, _, _ in rendered]
    print(
        f"# Ablation: {len(names)} clips x {args.frames} frames, N={args.particles} per joint, "
        f"tracker seed {args.seed}, {args.jobs} jobs"
    )
    print(
        f"# python {sys.version.split()[0]}, numpy {np.__version__}, {os.cpu_count()} CPUs; "
        f"render {t_render:.0f} s, total {t_total:.0f} s"
    )
    print(
        f"# cells: wrist mean 3D (mm) / wrist mean px / elbow mean 3D (mm) / wrist lost % "
        f"(3D error > {LOST_THRESHOLD_MM:.0f} mm); the start frame is excluded"
    )
    print()
    print("| configuration | " + " | ".join(names) + " | mean |")
    print("|---|" + "---|" * (len(names) + 1))
    means = []
    for r, (label, _, _) in enumerate(rows):
        per = [results[(r, n)] for n in names]
        means.append(_mean(per))
        print(f"| {label} | " + " | ".join(_cell(m) for m in per) + f" | {_cell(means[-1])} |")
    print()
    for r, (label, _, _) in enumerate(rows):
        parts = []
        for n in names:
            m = results[(r, n)]
            parts.append(
                f"{n} w3d={m['wrist_3d']:.1f} wpx={m['wrist_px']:.2f} e3d={m['elbow_3d']:.1f} "
                f"lost={m['wrist_lost']:.1f}% wmax={m['wrist_max']:.0f} "
                f"fallback={m['fallback_frames']} ms={m['ms']:.1f}"
            )
        m = means[r]
        parts.append(
            f"mean w3d={m['wrist_3d']:.1f} wpx={m['wrist_px']:.2f} e3d={m['elbow_3d']:.1f} "
            f"lost={m['wrist_lost']:.1f}%"
        )
        print(f"{label}: " + "; ".join(parts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
