"""The paper's experiments (section 4, Tables 1-3) on any clips: the library behind ``jcmm-viz
bench``.

Every (clip, preset, algorithm, N, repeat) is a :class:`Task` run by :func:`run_task` in a
fresh worker process (``multiprocessing`` with one task per child): a 2-frame warm-up (loads
the numba cache), then the timed :func:`jcmm_viz.pipeline.run` without observers, then the
same frames decoded alone. The tracker is deterministic, so the repeats of a setting must
agree bit for bit on the errors (:func:`collect` checks a fingerprint and refuses otherwise);
every time is the median over the repeats.

:func:`render_tables` writes the three tables with the paper's figures beside ours,
:func:`results_document` the JSON, :func:`save_plots` the figures (matplotlib when it is
installed, else drawn with OpenCV: PNGs are always produced).
"""

from __future__ import annotations

import hashlib
import math
import multiprocessing
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from jcmm_viz.errors import JcmmError
from jcmm_viz.metrics import (
    AXES,
    Figure,
    JointMetrics,
    MetricsCollector,
    figure_rows,
    format_value,
    markdown_table,
)

__all__ = [
    "BenchError",
    "Task",
    "Measurement",
    "Setting",
    "run_task",
    "run_tasks",
    "schedule",
    "growth_fit",
    "block_growth",
    "collect",
    "render_tables",
    "time_panels",
    "results_document",
    "save_plots",
    "machine_info",
    "PAPER_TABLE1",
    "PAPER_TABLE2",
    "PAPER_TABLE3",
]

# --------------------------------------------------------------------------- the paper's figures

#: Table 1: the right wrist's (Mean, Std) per axis of JCMMPF, by particles per joint N (the
#: paper's columns are the particles for all joints, K*N = 400, 300, 200, 100).
PAPER_TABLE1: dict[int, dict[str, tuple[float, float]]] = {
    200: {"X": (15.5854, 13.5604), "Y": (14.6420, 13.0121), "Z": (11.0992, 11.1532)},
    150: {"X": (14.8932, 12.9412), "Y": (14.8668, 12.9268), "Z": (11.3492, 11.9329)},
    100: {"X": (14.3304, 12.7845), "Y": (13.3681, 12.0737), "Z": (10.5854, 10.8260)},
    50: {"X": (15.8442, 13.2104), "Y": (14.1709, 12.2031), "Z": (11.6533, 11.3366)},
}

#: Table 2: ms per frame of (JCMMPF, SPF) by N, on a 2009 dual-core 1.8 GHz PC.
PAPER_TABLE2: dict[int, tuple[float, float]] = {
    200: (3029.0, 14653.0),
    150: (2066.0, 8650.0),
    100: (1882.0, 5253.0),
    50: (878.0, 2830.0),
}

#: Table 3: (Mean, Std) per axis of the right wrist by N and algorithm. The paper's text of the
#: table stops after the Z Mean row: SPF's Z Std is unknown (None); JCMMPF's columns repeat
#: Table 1, whose Z Std is used.
PAPER_TABLE3: dict[int, dict[str, dict[str, tuple[float, float | None]]]] = {
    200: {
        "jcmm": PAPER_TABLE1[200],
        "spf": {"X": (14.6005, 13.2656), "Y": (11.9950, 10.8131), "Z": (13.7927, None)},
    },
    150: {
        "jcmm": PAPER_TABLE1[150],
        "spf": {"X": (15.5477, 13.5994), "Y": (12.1771, 10.8082), "Z": (13.0867, None)},
    },
    100: {
        "jcmm": PAPER_TABLE1[100],
        "spf": {"X": (14.4146, 12.7099), "Y": (12.0101, 10.8933), "Z": (13.6143, None)},
    },
    50: {
        "jcmm": PAPER_TABLE1[50],
        "spf": {"X": (15.0641, 13.2622), "Y": (12.3643, 11.1384), "Z": (14.1985, None)},
    },
}

ALGORITHM_NAMES = {"jcmm": "JCMMPF", "spf": "SPF"}


class BenchError(JcmmError):
    """A benchmark cannot be completed (e.g. two repeats of a run disagree)."""


# --------------------------------------------------------------------------- one measurement


@dataclass(frozen=True)
class Task:
    """One timed run: a setting of one clip, repeat ``repeat``; frames ``[start, stop)``."""

    clip: str
    sidecar: str | None
    preset: str
    algorithm: str
    particles: int
    start: int
    stop: int
    repeat: int
    seed: int = 0
    views: tuple[str, ...] = ()  # the views tracked (empty: all of the clip's)

    @property
    def clip_id(self) -> str:
        """The clip as the tables name it: its path, with the view count when views are picked."""
        return clip_id(self.clip, self.views)

    @property
    def key(self) -> tuple:
        return (self.clip_id, self.preset, self.algorithm, self.particles)

    def label(self) -> str:
        return (
            f"{Path(self.clip_id).name} {self.preset} {ALGORITHM_NAMES[self.algorithm]} "
            f"N={self.particles} repeat {self.repeat + 1}"
        )


def clip_id(path: str, views: Sequence[str] = ()) -> str:
    """``path``, or ``path [k views: C1,C2]`` when ``views`` picks some of its views."""
    if not views:
        return str(path)
    return f"{path} [{len(views)} view{'s' * (len(views) > 1)}: {','.join(views)}]"


def _split_clip_id(text: str) -> tuple[str, str]:
    """``(path, suffix)`` of a :func:`clip_id`; the suffix is ``""`` or ``"-2views"``."""
    path, sep, rest = text.partition(" [")
    if not sep:
        return text, ""
    return path, f"-{rest.split(' ', 1)[0]}views"


def schedule(tasks: Sequence[Task]) -> list[Task]:
    """The order to run ``tasks`` in: round by round (every setting's first repeat, then every
    second one, ...), the slowest first within a round.

    Rounds spread a setting's repeats over the whole benchmark, so that a slow spell of the
    machine (other virtual machines on the host) slows one repeat of many settings, which
    the median discards, instead of every repeat of one setting. Slowest first (SPF by its
    N^2 combinations of two joints, JCMMPF by its N) lets parallel workers finish a round
    together.
    """

    def cost(task: Task) -> int:
        return task.particles**2 if task.algorithm == "spf" else task.particles

    return sorted(tasks, key=lambda t: (t.repeat, -cost(t)))


@dataclass
class Measurement:
    """What a worker sends back: the run's errors and its timings (ms)."""

    task: Task
    joints: tuple[str, ...]
    frames: list[int]  # the frames scored (the start frame is given, not tracked)
    errors: np.ndarray  # (F, K, 3) signed mm, NaN unknown
    pixel_errors: np.ndarray  # (F, K)
    tracked_frames: int
    tracking_median_ms: float  # median per frame of the tracker step + the wait for its frame
    tracking_mean_ms: float  # mean per frame after the first (which builds the model)
    total_ms: float  # the run's wall time / frames (setup included, no observers)
    cpu_ms: float  # this process's CPU time / frames
    decode_ms: float  # decoding the same frames alone, per frame
    fingerprint: str

    def summary(self, stop: int | None = None) -> dict[str, JointMetrics]:
        """The metrics of the frames before ``stop`` (all by default): those of a run
        stopped there, the tracker being causal."""
        keep = [i for i, f in enumerate(self.frames) if stop is None or f < stop]
        collector = MetricsCollector(
            self.joints,
            frames=[self.frames[i] for i in keep],
            errors=[self.errors[i] for i in keep],
            pixel_errors=[self.pixel_errors[i] for i in keep],
        )
        return collector.summary()

    def per_frame_3d(self) -> np.ndarray:
        """``(F, K)`` 3D errors in mm, as ``MetricsCollector.per_frame_3d``."""
        if not len(self.errors):
            return np.zeros((0, len(self.joints)))
        return np.linalg.norm(self.errors, axis=2)


def _fingerprint(errors: np.ndarray, pixel_errors: np.ndarray) -> str:
    digest = hashlib.sha256(np.ascontiguousarray(errors, np.float64).tobytes())
    digest.update(np.ascontiguousarray(pixel_errors, np.float64).tobytes())
    return digest.hexdigest()[:16]


def _decode_ms(clip, start: int, stop: int) -> float:
    t0 = time.perf_counter()
    count = sum(1 for _ in clip.frames(start, stop))
    return 1000.0 * (time.perf_counter() - t0) / max(count, 1)


def run_task(task: Task) -> Measurement:
    """Measure ``task`` in this process (the worker's job)."""
    from jcmm_viz.clip import load_clip
    from jcmm_viz.config import preset
    from jcmm_viz.pipeline import run

    clip = load_clip(task.clip, task.sidecar)
    if task.views:
        clip = clip.with_views(task.views)
    config = preset(task.preset, particles=task.particles, algorithm=task.algorithm, seed=task.seed)
    run(clip, config, start=task.start, stop=min(task.start + 2, task.stop))  # warm-up
    cpu0 = time.process_time()
    result = run(clip, config, start=task.start, stop=task.stop)
    cpu = time.process_time() - cpu0
    decode = _decode_ms(clip, task.start, task.stop)
    metrics = result.metrics
    k = len(metrics.joints)
    errors = np.array(metrics.errors, dtype=np.float64).reshape(-1, k, 3)
    pixels = np.array(metrics.pixel_errors, dtype=np.float64).reshape(-1, k)
    later = result.tracking_ms[1:] or result.tracking_ms
    frames = max(result.frames, 1)
    return Measurement(
        task=task,
        joints=tuple(metrics.joints),
        frames=list(metrics.frames),
        errors=errors,
        pixel_errors=pixels,
        tracked_frames=result.frames,
        tracking_median_ms=result.ms_per_frame["tracking"],
        tracking_mean_ms=float(np.mean(later)) if later else float("nan"),
        total_ms=result.ms_per_frame["total"],
        cpu_ms=1000.0 * cpu / frames,
        decode_ms=decode,
        fingerprint=_fingerprint(errors, pixels),
    )


def _worker(task: Task) -> tuple[Task, Measurement | None, str | None]:
    try:
        return task, run_task(task), None
    except JcmmError as exc:
        return task, None, str(exc)


def run_tasks(
    tasks: Sequence[Task],
    jobs: int = 1,
    progress: Callable[[int, int, Task, Measurement], None] | None = None,
    *,
    fresh_processes: bool = True,
) -> list[Measurement]:
    """Run every task, ``jobs`` at a time, each in a new worker process (``fresh_processes``;
    False runs them here, in order, for debugging). Raises :class:`BenchError` with the
    worker's one-line message when a task fails with a JcmmError."""
    done: list[Measurement] = []

    def handle(task, measurement, error):
        if error is not None:
            raise BenchError(f"{task.label()}: {error}")
        done.append(measurement)
        if progress is not None:
            progress(len(done), len(tasks), task, measurement)

    if not fresh_processes:
        for task in tasks:
            handle(*_worker(task))
        return done
    # One task per child: every repeat is a fresh process, forked from a fork server that
    # has imported the tracker and run nothing (quick, and no threads of the parent's are
    # forked); spawn where there is no fork server.
    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(["jcmm_viz.bench", "jcmm_viz.pipeline", "jcmm_viz.clip"])
    else:  # pragma: no cover - Windows
        context = multiprocessing.get_context("spawn")
    with context.Pool(processes=jobs, maxtasksperchild=1) as pool:
        for outcome in pool.imap_unordered(_worker, tasks):
            handle(*outcome)
    return done


# --------------------------------------------------------------------------- one setting


@dataclass
class Setting:
    """The repeats of one (clip, preset, algorithm, N): identical errors, median times."""

    clip: str
    preset: str
    algorithm: str
    particles: int  # per joint, N
    tracked_joints: int  # K
    start: int
    stop: int
    measurements: list[Measurement] = field(default_factory=list)

    @property
    def first(self) -> Measurement:
        return self.measurements[0]

    @property
    def particle_count(self) -> int:
        """The paper's count: K*N for JCMMPF, N^K combinations for SPF."""
        n, k = self.particles, self.tracked_joints
        return k * n if self.algorithm == "jcmm" else n**k

    def median(self, name: str) -> float:
        return float(statistics.median(getattr(m, name) for m in self.measurements))

    def times(self) -> dict[str, float]:
        out = {
            "tracking": self.median("tracking_median_ms"),
            "tracking_mean": self.median("tracking_mean_ms"),
            "total": self.median("total_ms"),
            "cpu": self.median("cpu_ms"),
            "decode": self.median("decode_ms"),
        }
        out["tracking_over_decode"] = out["tracking"] / out["decode"]
        return out


def collect(measurements: Iterable[Measurement], tracked: dict[str, int]) -> list[Setting]:
    """Group the repeats into settings, checking they agree bit for bit (the tracker is
    deterministic: a difference is a bug, and a benchmark of it would be meaningless)."""
    groups: dict[tuple, Setting] = {}
    for m in measurements:
        t = m.task
        setting = groups.get(t.key)
        if setting is None:
            setting = groups[t.key] = Setting(
                t.clip_id, t.preset, t.algorithm, t.particles, tracked[t.clip_id], t.start, t.stop
            )
        setting.measurements.append(m)
    for setting in groups.values():
        setting.measurements.sort(key=lambda m: m.task.repeat)
        prints = {m.fingerprint for m in setting.measurements}
        if len(prints) > 1:
            raise BenchError(
                f"{Path(setting.clip).name} {setting.preset} {setting.algorithm} "
                f"N={setting.particles}: the repeats disagree ({len(prints)} different "
                f"results); the tracker should be deterministic"
            )
    return list(groups.values())


def focus_joint(joints: Sequence[str], parents: Sequence[int]) -> str:
    """The joint the tables report: one named like a wrist, else the deepest leaf."""
    for name in joints:
        if "wrist" in name.lower():
            return name

    def depth(j: int) -> int:
        d = 0
        while parents[j] >= 0:
            j, d = parents[j], d + 1
        return d

    return joints[max(range(len(joints)), key=depth)]


# --------------------------------------------------------------------------- tables


def _f(value: float | None, digits: int = 2) -> str:
    return format_value(value, digits)


def _cell(ours: float | None, paper: float | None, digits: int = 2, paper_digits: int = 2):
    if paper is None:
        return _f(ours, digits)
    return f"{_f(ours, digits)} ({_f(paper, paper_digits)})"


@dataclass
class ClipBlock:
    """The settings of one clip under one preset, or (``pooled``) of all clips together."""

    title: str
    joint: str
    tracked_joints: int
    frames: str  # "A..B-1"
    spf_frames: str | None  # "A..B-1" when SPF ran on fewer frames
    spf_stop: int | None
    jcmm: dict[int, Setting]
    spf: dict[int, Setting]
    clip: str | None = None  # the clip's path (None for the pool)
    label: str = ""  # a short unique name for file names and legends
    pooled: list[ClipBlock] | None = None  # the clips, when this block pools them


def clip_labels(paths: Sequence[str]) -> dict[str, str]:
    """Short unique names: the file stem, with parent folders while stems collide."""
    labels: dict[str, str] = {}
    depth = 1
    split = {p: _split_clip_id(p) for p in paths}
    while True:
        labels = {
            p: "-".join(Path(path).with_suffix("").parts[-depth:]) + views
            for p, (path, views) in split.items()
        }
        if len(set(labels.values())) == len(labels) or depth > 8:
            return labels
        depth += 1


def _span(start: int, stop: int) -> str:
    return f"{start}..{stop - 1}"


def make_blocks(
    settings: list[Setting], clips: dict[str, dict], pool: bool = True
) -> tuple[list[ClipBlock], dict[str, list[Setting]]]:
    """One block per clip (in ``clips`` order: path -> dict(joint, tracked, start, stop,
    spf_stop)) and, with ``pool`` and several clips, a block pooling them."""
    by_clip: dict[str, list[Setting]] = {path: [] for path in clips}
    for s in settings:
        by_clip[s.clip].append(s)
    labels = clip_labels(list(clips))
    blocks = []
    for path, info in clips.items():
        runs = by_clip[path]
        spf_stop = info.get("spf_stop")
        limited = spf_stop is not None and spf_stop < info["stop"]
        blocks.append(
            ClipBlock(
                title=f"Clip `{path}`",
                joint=info["joint"],
                tracked_joints=info["tracked"],
                frames=_span(info["start"], info["stop"]),
                spf_frames=_span(info["start"], spf_stop) if limited else None,
                spf_stop=spf_stop if limited else None,
                jcmm={s.particles: s for s in runs if s.algorithm == "jcmm"},
                spf={s.particles: s for s in runs if s.algorithm == "spf"},
                clip=path,
                label=labels[path],
            )
        )
    # One pool per view count (clips tracked with k of their views pool with each other only).
    groups: dict[str, list[ClipBlock]] = {}
    for block in blocks:
        groups.setdefault(_split_clip_id(block.clip)[1], []).append(block)
    for suffix, group in groups.items():
        if not pool or len(group) < 2:
            continue
        if len({(b.joint, b.tracked_joints) for b in group}) != 1:
            continue
        views = f" with {suffix[1:-5]} views" if suffix else ""
        blocks.append(
            ClipBlock(
                title=f"All {len(group)} clips{views} pooled (every scored frame of every clip)",
                joint=group[0].joint,
                tracked_joints=group[0].tracked_joints,
                frames="of each clip above",
                spf_frames="pooled" if any(b.spf_frames for b in group) else None,
                spf_stop=None,
                jcmm={},
                spf={},
                label="pooled" + suffix,
                pooled=list(group),
            )
        )
    return blocks, by_clip


def _pooled_metrics(parts: list[tuple[Measurement, int | None]], joint: str) -> JointMetrics | None:
    """The metrics over the frames of several runs pooled (the paper's Mean over frames)."""
    if not parts:
        return None
    first = parts[0][0]
    frames, errors, pixels = [], [], []
    for m, stop in parts:
        keep = [i for i, f in enumerate(m.frames) if stop is None or f < stop]
        frames += [m.frames[i] for i in keep]
        errors += [m.errors[i] for i in keep]
        pixels += [m.pixel_errors[i] for i in keep]
    collector = MetricsCollector(first.joints, frames=frames, errors=errors, pixel_errors=pixels)
    return collector.summary().get(joint)


def block_metrics(block: ClipBlock, algorithm: str, n: int, spf_frames_only: bool = False):
    """The focus joint's metrics of one algorithm and N in ``block`` (``spf_frames_only``:
    over SPF's frames, for the side-by-side Table 3)."""
    parts = block.pooled if block.pooled is not None else [block]
    runs = []
    for part in parts:
        setting = (part.jcmm if algorithm == "jcmm" else part.spf).get(n)
        if setting is None:
            continue
        stop = part.spf_stop if (spf_frames_only and algorithm == "jcmm") else None
        runs.append((setting.first, stop))
    return _pooled_metrics(runs, block.joint)


def block_times(block: ClipBlock, algorithm: str, n: int) -> dict[str, float] | None:
    """Median times of a setting; pooled: the frame-weighted mean of the clips' medians."""
    parts = block.pooled if block.pooled is not None else [block]
    found = []
    for part in parts:
        setting = (part.jcmm if algorithm == "jcmm" else part.spf).get(n)
        if setting is not None:
            found.append((setting.times(), setting.first.tracked_frames))
    if not found:
        return None
    weight = sum(w for _, w in found)
    keys = found[0][0].keys()
    return {k: sum(t[k] * w for t, w in found) / weight for k in keys}


def growth_fit(counts: Sequence[float], times: Sequence[float]) -> dict[str, Any] | None:
    """The least-squares line ``time = fixed_ms + per_particle_ms * count`` through the
    points, with its coefficient of determination ``r2``; None with fewer than two distinct
    counts. ``r2`` is None for two points (any line fits them) or when the times are all
    equal (nothing to explain)."""
    x = np.asarray(counts, dtype=float)
    y = np.asarray(times, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"counts {x.shape} and times {y.shape} must be equal 1-D shapes")
    if np.unique(x).size < 2:
        return None
    slope, fixed = np.polyfit(x, y, 1)
    residual = float(np.sum((y - (fixed + slope * x)) ** 2))
    spread = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - residual / spread if x.size > 2 and spread > 0 else None
    return {"fixed_ms": float(fixed), "per_particle_ms": float(slope), "r2": r2, "points": x.size}


def _particle_count(algorithm: str, n: int, k: int) -> int:
    """What each algorithm's time should grow with: K*N particles, N^K combinations."""
    return k * n if algorithm == "jcmm" else n**k


def block_growth(block: ClipBlock, algorithm: str) -> dict[str, dict | None]:
    """:func:`growth_fit` of the block's median times against the particle count (K*N for
    JCMMPF, N^K for SPF), and of the paper's Table 2 at the same N (two tracked joints)."""
    ns = sorted(_jcmm_ns(block) if algorithm == "jcmm" else _spf_ns(block))
    k = block.tracked_joints
    times = {n: block_times(block, algorithm, n) for n in ns}
    ours = [(n, t["tracking"]) for n, t in times.items() if t is not None]
    paper = [n for n in ns if n in PAPER_TABLE2] if k == 2 else []
    column = 0 if algorithm == "jcmm" else 1
    return {
        "ours": growth_fit(
            [_particle_count(algorithm, n, k) for n, _ in ours], [t for _, t in ours]
        ),
        "paper": growth_fit(
            [_particle_count(algorithm, n, k) for n in paper],
            [PAPER_TABLE2[n][column] for n in paper],
        ),
    }


def _plain(value: float) -> str:
    """Two decimals under 10, one under 100, none above; never in exponent form: 2.45, 31.4,
    10040."""
    size = abs(value)
    return f"{value:.0f}" if size >= 100 else f"{value:.1f}" if size >= 10 else f"{value:.2f}"


def _growth_text(fit: dict, count: str) -> str:
    fixed, slope = fit["fixed_ms"], 1000 * fit["per_particle_ms"]
    text = f"{_plain(fixed)} ms {'-' if slope < 0 else '+'} {_plain(abs(slope))} µs × {count}"
    return text + ("" if fit["r2"] is None else f" (R² {fit['r2']:.3f})")


def render_tables(preset: str, blocks: list[ClipBlock], particles: list[int], notes: list[str]):
    """The markdown of the three tables for every block (clip, then the pool)."""
    ns = sorted(particles, reverse=True)  # the paper's order: N = 200, 150, 100, 50
    out = [f"# Benchmark: preset `{preset}`", ""]
    out += notes + [""]
    out += _views_summary(blocks, ns)
    for block in blocks:
        out += _render_block(block, ns)
    return "\n".join(out).rstrip() + "\n"


def _views_summary(blocks: list[ClipBlock], ns: list[int]) -> list[str]:
    """With ``--views``: one table of what each camera adds, JCMMPF per clip and view count
    (the focus joint's 3D mean error, lost frames, ms per frame); nothing otherwise."""
    if not any(_split_clip_id(b.clip or "")[1] or b.label.startswith("pooled-") for b in blocks):
        return []
    out = [
        "## What each camera adds (JCMMPF)",
        "",
        "| clip | N | 3D mean (mm) | lost (%) | ms per frame |",
        "|---|---|---|---|---|",
    ]
    for block in blocks:
        name = block.title if block.pooled is not None else f"`{block.clip}`"
        for n in ns:
            metrics, times = block_metrics(block, "jcmm", n), block_times(block, "jcmm", n)
            if metrics is None:
                continue
            ms = _f(times["tracking"]) if times else "–"
            out.append(
                f"| {name} | {n} | {metrics.mean_3d:.1f} | {100 * metrics.lost_fraction:.1f} "
                f"| {ms} |"
            )
    return out + [""]


def _render_block(block: ClipBlock, ns: list[int]) -> list[str]:
    k = block.tracked_joints
    joint = block.joint
    out = [f"## {block.title}", ""]
    out.append(
        f"Frames {block.frames}; K = {k} tracked joints; the joint reported is `{joint}`. "
        "Each cell: ours (the paper's figure in parentheses). Mean and Std in mm (Eqn 14/15: "
        "mean absolute error per axis and its standard deviation); 3D = mean Euclidean "
        "error, px = mean reprojection error, lost = share of frames with a 3D error over "
        "100 mm."
    )
    if block.spf_frames:
        where = (
            "fewer frames of each clip (`--spf-frames`, see above)"
            if block.pooled is not None
            else f"frames {block.spf_frames} only (`--spf-frames`)"
        )
        out.append("")
        out.append(f"SPF ran on {where}; Table 3 compares JCMMPF over the same frames.")
    out.append("")
    # Table 1
    if _jcmm_ns(block):
        out.append(f"### Table 1: JCMMPF, `{joint}` error by particles for all joints (K*N)")
        out.append("")
        cols = [n for n in ns if n in _jcmm_ns(block)]
        header = ["", ""] + [f"{k * n} (N={n})" for n in cols]

        def table1_cell(figure: Figure, column: int, m: JointMetrics | None) -> str:
            axes = PAPER_TABLE1.get(cols[column], {}) if k == 2 else {}
            return _versus_paper(figure, m, axes)

        columns = [block_metrics(block, "jcmm", n) for n in cols]
        out += markdown_table(header, figure_rows(columns, table1_cell)) + [""]
    # Table 2
    out.append("### Table 2: time per frame (ms), particle counts K*N and N^K")
    out.append("")
    cols = [n for n in ns if n in _jcmm_ns(block) or n in _spf_ns(block)]
    header = ["", ""] + [f"N={n}" for n in cols]
    rows = []
    for alg, idx in (("jcmm", 0), ("spf", 1)):
        have = _jcmm_ns(block) if alg == "jcmm" else _spf_ns(block)
        if not have:
            continue
        times = {n: block_times(block, alg, n) for n in cols}
        row = [ALGORITHM_NAMES[alg], "Time (ms)"]
        for n in cols:
            t = times[n]
            paper = PAPER_TABLE2.get(n, (None, None))[idx] if k == 2 else None
            row.append(_cell(None if t is None else t["tracking"], paper, 2, 0))
        rows.append(row)
        count = [_particle_count(alg, n, k) for n in cols]
        paper_count = [_particle_count(alg, n, 2) for n in cols]
        rows.append(
            ["", "Particle count"]
            + [
                f"{c} ({p})" if (k == 2 and n in PAPER_TABLE2) else str(c)
                for c, p, n in zip(count, paper_count, cols, strict=True)
            ]
        )
        rows.append(
            ["", "tracking / decode"]
            + [_f(None if times[n] is None else times[n]["tracking_over_decode"], 1) for n in cols]
        )
    if _jcmm_ns(block) and _spf_ns(block):
        row = ["SPF / JCMMPF", "time ratio"]
        for n in cols:
            tj, ts = block_times(block, "jcmm", n), block_times(block, "spf", n)
            ours = ts["tracking"] / tj["tracking"] if tj and ts else None
            paper = (
                PAPER_TABLE2[n][1] / PAPER_TABLE2[n][0] if (k == 2 and n in PAPER_TABLE2) else None
            )
            row.append(_cell(ours, paper, 1, 1))
        rows.append(row)
    decode = [block_times(block, a, n) for a in ("jcmm", "spf") for n in cols]
    decode = [t["decode"] for t in decode if t]
    out += markdown_table(header, rows) + [""]
    out.append(
        "Time: median over the repeats of the median per-frame time of the tracker's step "
        "with the wait for its frame, decoded meanwhile in a background thread (no "
        "recording); decode alone: "
        f"{_f(statistics.median(decode) if decode else None)} ms per frame. The paper's "
        "times are from a 2009 dual-core 1.8 GHz PC: compare the ratios, not the ms."
    )
    out.append("")
    growth = []
    for alg, count in (("jcmm", "K*N"), ("spf", "N^K")):
        fits = block_growth(block, alg)
        if fits["ours"] is None:
            continue
        text = f"{ALGORITHM_NAMES[alg]} {_growth_text(fits['ours'], count)}"
        if fits["paper"] is not None:
            text += f"; the paper: {_growth_text(fits['paper'], count)}"
        growth.append(text)
    if growth:
        out.append(
            "Growth, the least-squares line of the times against the particle count: "
            + "; ".join(growth)
            + "."
        )
        out.append("")
    # Table 3
    if _jcmm_ns(block) and _spf_ns(block):
        both = [n for n in ns if n in _jcmm_ns(block) and n in _spf_ns(block)]
        if both:
            out.append(f"### Table 3: JCMMPF and SPF, `{joint}` error side by side")
            out.append("")
            header = ["", ""]
            for n in both:
                header += [f"N={n} JCMMPF", f"N={n} SPF"]
            runs = [(n, alg) for n in both for alg in ("jcmm", "spf")]

            def table3_cell(figure: Figure, column: int, m: JointMetrics | None) -> str:
                n, alg = runs[column]
                axes = PAPER_TABLE3[n][alg] if k == 2 and n in PAPER_TABLE3 else {}
                return _versus_paper(figure, m, axes)

            columns = [block_metrics(block, alg, n, spf_frames_only=True) for n, alg in runs]
            out += markdown_table(header, figure_rows(columns, table3_cell)) + [""]
            out.append(
                "The paper's Table 3 stops after the Z Mean row: its SPF Z Std is unknown (–); "
                "its JCMMPF columns repeat Table 1."
            )
            out.append("")
    return out


def _versus_paper(
    figure: Figure, m: JointMetrics | None, paper: dict[str, tuple[float, float | None]]
) -> str:
    """A Table 1/3 cell: ours, then the paper's figure in parentheses where ``paper`` (its
    (Mean, Std) by axis) has the axis; a figure the paper does not give shows as "(–)"."""
    if figure.axis is None:
        return figure.text(m)
    theirs = None
    if AXES[figure.axis] in paper:
        theirs = paper[AXES[figure.axis]][0 if figure.key == "mean" else 1]
        theirs = math.nan if theirs is None else theirs
    return _cell(None if m is None else figure.value(m), theirs, figure.digits, 4)


def _jcmm_ns(block: ClipBlock) -> set[int]:
    if block.pooled is not None:
        return set().union(*(_jcmm_ns(b) for b in block.pooled))
    return set(block.jcmm)


def _spf_ns(block: ClipBlock) -> set[int]:
    if block.pooled is not None:
        return set().union(*(_spf_ns(b) for b in block.pooled))
    return set(block.spf)


# --------------------------------------------------------------------------- JSON


def _clean(value):
    """JSON-safe: NaN and infinities become None, numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def setting_document(setting: Setting, joint: str, spf_stop: int | None) -> dict:
    m = setting.first
    per_frame = m.per_frame_3d()
    out = {
        "algorithm": setting.algorithm,
        "particles_per_joint": setting.particles,
        "particles": setting.particle_count,
        "frames": [setting.start, setting.stop],
        "tracked_frames": m.tracked_frames,
        "per_joint": {name: jm.as_dict() for name, jm in m.summary().items()},
        "ms_per_frame": setting.times(),
        "repeats": [
            {
                "tracking": r.tracking_median_ms,
                "tracking_mean": r.tracking_mean_ms,
                "total": r.total_ms,
                "cpu": r.cpu_ms,
                "decode": r.decode_ms,
            }
            for r in setting.measurements
        ],
        "fingerprint": m.fingerprint,
        "per_frame_3d": {
            "frames": m.frames,
            **{name: per_frame[:, j] for j, name in enumerate(m.joints)},
        },
    }
    if setting.algorithm == "jcmm" and spf_stop is not None:
        out["per_joint_spf_frames"] = {
            name: jm.as_dict() for name, jm in m.summary(spf_stop).items()
        }
    return out


def results_document(
    preset: str, blocks: list[ClipBlock], settings: dict[str, list[Setting]], header: dict
) -> dict:
    """The results.json document of one preset."""
    clips = []
    for block in blocks:
        if block.pooled is not None:
            continue
        path = block.clip
        clips.append(
            {
                "clip": Path(path).name,
                "label": block.label,
                "path": path,
                "joint": block.joint,
                "tracked_joints": block.tracked_joints,
                "frames": block.frames,
                "spf_frames": block.spf_frames,
                "growth": {alg: block_growth(block, alg) for alg in ("jcmm", "spf")},
                "settings": [
                    setting_document(s, block.joint, block.spf_stop) for s in settings[path]
                ],
            }
        )
    doc = {"schema": "jcmm-bench/1", "preset": preset, **header, "clips": clips}
    pooled = [b for b in blocks if b.pooled is not None]
    if pooled:
        block = pooled[0]
        doc["pooled"] = {
            "joint": block.joint,
            "growth": {alg: block_growth(block, alg) for alg in ("jcmm", "spf")},
            "settings": [
                {
                    "algorithm": alg,
                    "particles_per_joint": n,
                    "metrics": _metrics_dict(block_metrics(block, alg, n)),
                    "metrics_spf_frames": _metrics_dict(block_metrics(block, alg, n, True)),
                    "ms_per_frame": block_times(block, alg, n),
                }
                for alg, ns in (("jcmm", _jcmm_ns(block)), ("spf", _spf_ns(block)))
                for n in sorted(ns)
            ],
        }
    return _clean(doc)


def _metrics_dict(m: JointMetrics | None) -> dict | None:
    return None if m is None else m.as_dict()


def machine_info() -> dict:
    """nproc, CPU model, Python and library versions."""
    import cv2
    import numpy

    try:
        import numba

        numba_version = numba.__version__
    except ImportError:  # pragma: no cover
        numba_version = None
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as stream:
            for line in stream:
                if line.lower().startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:  # pragma: no cover - not Linux
        pass
    return {
        "nproc": os.cpu_count(),
        "cpu": cpu,
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "numpy": numpy.__version__,
        "numba": numba_version,
        "opencv": cv2.__version__,
    }


# --------------------------------------------------------------------------- plots

PALETTE = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
]


@dataclass
class Series:
    """A line: ``x``, ``y`` (NaN breaks it), label, RGB colour, dashed or solid, markers."""

    x: Sequence[float]
    y: Sequence[float]
    label: str
    colour: tuple[int, int, int]
    dashed: bool = False
    marker: bool = True
    width: int = 2


@dataclass
class Panel:
    title: str
    xlabel: str
    ylabel: str
    series: list[Series]
    logx: bool = False
    logy: bool = False


def have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def save_figure(path: Path, panels: list[Panel], title: str, backend: str = "auto") -> str:
    """Write ``panels`` stacked as one PNG; returns the backend used (matplotlib, opencv)."""
    if backend == "auto":
        backend = "matplotlib" if have_matplotlib() else "opencv"
    if backend == "matplotlib":
        _save_matplotlib(path, panels, title)
    elif backend == "opencv":
        _save_opencv(path, panels, title)
    else:
        raise ValueError(f"unknown plot backend {backend!r}")
    return backend


def _save_matplotlib(path: Path, panels: list[Panel], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 3.8 * len(panels)), squeeze=False)
    for ax, panel in zip(axes[:, 0], panels, strict=True):
        for s in panel.series:
            ax.plot(
                s.x,
                s.y,
                linestyle="--" if s.dashed else "-",
                marker="o" if s.marker else None,
                markersize=4,
                linewidth=s.width * 0.75,
                color=tuple(c / 255 for c in s.colour),
                label=s.label,
            )
        if panel.logx:
            ax.set_xscale("log")
        if panel.logy:
            ax.set_yscale("log")
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel(panel.xlabel)
        ax.set_ylabel(panel.ylabel)
        ax.grid(True, which="both", alpha=0.3)
        if panel.series:
            ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# OpenCV drawing: a canvas per panel, axes and ticks by hand (log axes in decades).
_W, _H = 1000, 400
_LEFT, _RIGHT, _TOP, _BOTTOM = 80, 250, 36, 56
_FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX


def _nice_ticks(lo: float, hi: float, count: int = 6) -> list[float]:
    if not hi > lo:
        return [lo]
    raw = (hi - lo) / count
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step) * step
    ticks = []
    t = first
    while t <= hi + 1e-9 * step:
        ticks.append(round(t, 10))
        t += step
    return ticks


def _log_ticks(lo: float, hi: float) -> list[float]:
    """Decades, with 2 and 5 in between when the range spans less than 3 decades."""
    a, b = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
    mult = (1, 2, 5) if b - a <= 3 else (1,)
    ticks = [m * 10.0**e for e in range(a, b + 1) for m in mult]
    return [t for t in ticks if lo * 0.999 <= t <= hi * 1.001]


def _tick_label(v: float) -> str:
    if v == 0:
        return "0"
    if abs(v) >= 1e5 or abs(v) < 1e-3:
        return f"{v:.0e}"
    if float(v).is_integer():
        return str(int(v))
    return f"{v:g}"


def _bounds(values: list[float], log: bool) -> tuple[float, float]:
    vals = [v for v in values if math.isfinite(v) and (v > 0 or not log)]
    if not vals:
        return (1.0, 10.0) if log else (0.0, 1.0)
    lo, hi = min(vals), max(vals)
    if log:
        if hi / lo < 1.5:
            lo, hi = lo / 1.5, hi * 1.5
        return lo / 1.15, hi * 1.15
    if hi == lo:
        return lo - 1.0, hi + 1.0
    pad = 0.05 * (hi - lo)
    return (0.0 if lo >= 0 and lo - pad < 0 else lo - pad), hi + pad


def _save_opencv(path: Path, panels: list[Panel], title: str) -> None:
    import cv2

    images = [_draw_panel(panel) for panel in panels]
    banner = np.full((34, _W, 3), 255, np.uint8)
    cv2.putText(banner, title, (10, 24), _FONT, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    canvas = np.concatenate([banner, *images], axis=0)
    if not cv2.imwrite(str(path), canvas, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise OSError(f"{path}: cannot write the PNG")


def _draw_panel(panel: Panel) -> np.ndarray:
    import cv2

    img = np.full((_H, _W, 3), 255, np.uint8)
    xs = [float(v) for s in panel.series for v in s.x]
    ys = [float(v) for s in panel.series for v in s.y]
    x0, x1 = _bounds(xs, panel.logx)
    y0, y1 = _bounds(ys, panel.logy)
    px0, px1, py0, py1 = _LEFT, _W - _RIGHT, _H - _BOTTOM, _TOP

    def tx(v):
        if panel.logx:
            return px0 + (math.log10(v) - math.log10(x0)) / (math.log10(x1) - math.log10(x0)) * (
                px1 - px0
            )
        return px0 + (v - x0) / (x1 - x0) * (px1 - px0)

    def ty(v):
        if panel.logy:
            return py0 + (math.log10(v) - math.log10(y0)) / (math.log10(y1) - math.log10(y0)) * (
                py1 - py0
            )
        return py0 + (v - y0) / (y1 - y0) * (py1 - py0)

    black, grey = (0, 0, 0), (225, 225, 225)
    xticks = _log_ticks(x0, x1) if panel.logx else _nice_ticks(x0, x1)
    yticks = _log_ticks(y0, y1) if panel.logy else _nice_ticks(y0, y1)
    for t in xticks:
        x = int(round(tx(t)))
        cv2.line(img, (x, py1), (x, py0), grey, 1)
        cv2.line(img, (x, py0), (x, py0 + 5), black, 1)
        label = _tick_label(t)
        (w, _), _ = cv2.getTextSize(label, _FONT, 0.42, 1)
        cv2.putText(img, label, (x - w // 2, py0 + 20), _FONT, 0.42, black, 1, cv2.LINE_AA)
    for t in yticks:
        y = int(round(ty(t)))
        cv2.line(img, (px0, y), (px1, y), grey, 1)
        cv2.line(img, (px0 - 5, y), (px0, y), black, 1)
        label = _tick_label(t)
        (w, h), _ = cv2.getTextSize(label, _FONT, 0.42, 1)
        cv2.putText(img, label, (px0 - 8 - w, y + h // 2), _FONT, 0.42, black, 1, cv2.LINE_AA)
    cv2.rectangle(img, (px0, py1), (px1, py0), black, 1)
    cv2.putText(img, panel.title, (px0, 22), _FONT, 0.5, black, 1, cv2.LINE_AA)
    (w, _), _ = cv2.getTextSize(panel.xlabel, _FONT, 0.45, 1)
    cv2.putText(
        img, panel.xlabel, ((px0 + px1 - w) // 2, _H - 12), _FONT, 0.45, black, 1, cv2.LINE_AA
    )
    # The y label, written horizontally on its own strip and turned a quarter.
    (w, h), _ = cv2.getTextSize(panel.ylabel, _FONT, 0.45, 1)
    strip = np.full((h + 8, w + 4, 3), 255, np.uint8)
    cv2.putText(strip, panel.ylabel, (2, h + 2), _FONT, 0.45, black, 1, cv2.LINE_AA)
    strip = cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE)
    sh, sw = strip.shape[:2]
    top = max(0, (py0 + py1) // 2 - sh // 2)
    if sh <= _H - top:
        img[top : top + sh, 6 : 6 + sw] = strip
    for i, s in enumerate(panel.series):
        colour = tuple(int(c) for c in reversed(s.colour))  # RGB -> BGR
        points = []
        for xv, yv in zip(s.x, s.y, strict=True):
            xv, yv = float(xv), float(yv)
            ok = math.isfinite(xv) and math.isfinite(yv)
            ok = ok and (xv > 0 or not panel.logx) and (yv > 0 or not panel.logy)
            points.append((tx(xv), ty(yv)) if ok else None)
        _polyline(img, points, colour, s.width, s.dashed)
        if s.marker:
            for p in points:
                if p is not None:
                    cv2.circle(
                        img, (int(round(p[0])), int(round(p[1]))), 3, colour, -1, cv2.LINE_AA
                    )
        # Legend entry.
        ly = _TOP + 10 + 18 * i
        lx = px1 + 14
        if ly < _H - 8:
            _polyline(img, [(lx, ly), (lx + 26, ly)], colour, s.width, s.dashed)
            cv2.putText(img, s.label[:30], (lx + 32, ly + 4), _FONT, 0.38, black, 1, cv2.LINE_AA)
    return img


def _polyline(img, points, colour, width: int, dashed: bool) -> None:
    """Join consecutive points (None breaks the line); dashed: 8 px on, 6 px off."""
    import cv2

    def seg(p, q):
        p = (int(round(p[0])), int(round(p[1])))
        q = (int(round(q[0])), int(round(q[1])))
        cv2.line(img, p, q, colour, width, cv2.LINE_AA)

    carry = 0.0
    for p, q in zip(points, points[1:], strict=False):
        if p is None or q is None:
            carry = 0.0
            continue
        if not dashed:
            seg(p, q)
            continue
        length = math.hypot(q[0] - p[0], q[1] - p[1])
        t = -carry
        while t < length:
            a = max(t, 0.0)
            b = min(t + 8.0, length)
            if b > a:
                f0, f1 = a / length, b / length
                seg(
                    (p[0] + (q[0] - p[0]) * f0, p[1] + (q[1] - p[1]) * f0),
                    (p[0] + (q[0] - p[0]) * f1, p[1] + (q[1] - p[1]) * f1),
                )
            t += 14.0
        carry = t - length


def time_panels(blocks: list[ClipBlock], preset: str) -> list[Panel]:
    """The panels of ``bench_time.png``: ms per frame against N on log axes (both
    algorithms, the paper's times, lines of the K*N and N^K growths), then each algorithm's
    times against its own particle count on linear axes with the least-squares growth line
    of the pooled clips (:func:`block_growth`)."""
    clips = [b for b in blocks if b.pooled is None]
    # Every clip's times per algorithm against N, drawn again below against the count.
    measured: list[tuple[str, ClipBlock, Series]] = []
    for c, block in enumerate(clips):
        for alg in ("jcmm", "spf"):
            group = block.jcmm if alg == "jcmm" else block.spf
            if group:
                ns = sorted(group)
                ts = [group[n].times()["tracking"] for n in ns]
                colour = PALETTE[(2 * c + (alg == "spf")) % len(PALETTE)]
                label = f"{ALGORITHM_NAMES[alg]} {block.label}"
                measured.append((alg, block, Series(ns, ts, label, colour)))
    series = [line for _, _, line in measured]
    anchors: dict[str, tuple[float, float]] = {}
    for alg, _, line in measured:
        anchors.setdefault(alg, (line.x[0], line.y[0]))
    k = clips[0].tracked_joints if clips else 2
    if k == 2:
        ns = sorted(PAPER_TABLE2)
        for idx, alg, grey in ((0, "JCMMPF", (0, 0, 0)), (1, "SPF", (120, 120, 120))):
            times = [PAPER_TABLE2[n][idx] for n in ns]
            series.append(Series(ns, times, f"{alg} paper (2009 PC)", grey, dashed=True))
    # The growths K*N and N^K, both drawn from our first JCMMPF point (or SPF's without it).
    all_ns = sorted({n for s in series for n in s.x})
    for alg, power, colour in (("jcmm", 1, (90, 160, 90)), ("spf", k, (200, 90, 90))):
        anchor = anchors.get("jcmm", anchors.get("spf"))
        if anchor is None or len(all_ns) < 2:
            continue
        n0, t0 = anchor
        label = "~ K*N (slope 1)" if alg == "jcmm" else f"~ N^{k} (slope {k})"
        ys = [t0 * (n / n0) ** power for n in all_ns]
        series.append(Series(all_ns, ys, label, colour, dashed=True, marker=False, width=1))
    panel = Panel(
        f"time per frame against N ({preset})",
        "N, particles per joint (log)",
        "ms per frame (log)",
        series,
        logx=True,
        logy=True,
    )
    panels = [panel]
    # Each algorithm against its own particle count on linear axes, with the growth line.
    whole = next((b for b in blocks if b.pooled is not None), clips[0] if clips else None)
    for alg, count in (("jcmm", "K*N"), ("spf", f"N^{k}")):
        lines = [
            replace(line, x=[_particle_count(alg, n, block.tracked_joints) for n in line.x])
            for kind, block, line in measured
            if kind == alg
        ]
        fit = None if whole is None else block_growth(whole, alg)["ours"]
        if not lines or fit is None:
            continue
        xs = sorted({x for line in lines for x in line.x})
        ends = [xs[0], xs[-1]]
        ys = [fit["fixed_ms"] + fit["per_particle_ms"] * x for x in ends]
        lines.append(
            Series(ends, ys, "least-squares line", (0, 0, 0), dashed=True, marker=False, width=1)
        )
        panels.append(
            Panel(
                f"{ALGORITHM_NAMES[alg]} against {count} ({preset}): {_growth_text(fit, count)}",
                f"{count}, {'particles' if alg == 'jcmm' else 'combinations'} scored per frame",
                "ms per frame",
                lines,
            )
        )
    return panels


def save_plots(
    out_dir: Path,
    preset: str,
    blocks: list[ClipBlock],
    settings: dict[str, list[Setting]],
    backend: str = "auto",
) -> list[Path]:
    """``bench_time.png`` (the panels of :func:`time_panels`) and ``bench_error_<clip>.png``
    (per-frame 3D error of every setting, one panel per tracked joint)."""
    written = [out_dir / "bench_time.png"]
    clips = [b for b in blocks if b.pooled is None]
    title = f"jcmm-viz bench: time per frame, preset {preset}"
    save_figure(written[0], time_panels(blocks, preset), title, backend)
    for block in clips:
        runs = sorted(settings[block.clip], key=lambda s: (s.algorithm, s.particles))
        if not runs:
            continue
        panels = []
        for j, name in enumerate(runs[0].first.joints):
            curves = [s.first.per_frame_3d()[:, j] for s in runs]
            if all(np.nan_to_num(c).max(initial=0.0) == 0.0 for c in curves):
                continue  # a held root: nothing to show
            lines = [
                Series(
                    s.first.frames,
                    curve,
                    f"{ALGORITHM_NAMES[s.algorithm]} N={s.particles}",
                    PALETTE[i % len(PALETTE)],
                    dashed=s.algorithm == "spf",
                    marker=False,
                    width=1,
                )
                for i, (s, curve) in enumerate(zip(runs, curves, strict=True))
            ]
            panels.append(Panel(f"{name}: 3D error per frame", "frame", "3D error (mm)", lines))
        if panels:
            path = out_dir / f"bench_error_{block.label}.png"
            save_figure(path, panels, f"jcmm-viz bench: {block.clip}, preset {preset}", backend)
            written.append(path)
    return written
