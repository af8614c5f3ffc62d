"""``jcmm-viz bench CLIP...``: the paper's Tables 1-3 (and plots) measured on clips."""

from __future__ import annotations

import itertools
import json
import shlex
import sys
from pathlib import Path

import click

from jcmm_viz.cli.options import (
    INTEGER,
    DeferredStop,
    _frame_range,
    check_memory,
    check_spf,
    exit_code_of,
    frame_bounds,
    knob_callback,
    load_clip_or_fail,
    report_errors,
    whole_number,
)
from jcmm_viz.cli.outputs import CommandError, Output, check_outputs, output_folder
from jcmm_viz.config import PRESETS, preset

__all__ = ["bench"]

DEFAULT_PARTICLES = "50,100,150,200"


def _int_list(ctx, param, value):
    if value is None:
        return None
    what = "view count" if param.name == "view_counts" else "particle count"
    items = [v.strip() for v in str(value).split(",")]
    try:
        numbers = [whole_number(v) for v in items]
    except ValueError:
        raise click.BadParameter(
            f"{value!r} is not a comma-separated list of integers (e.g. 50,100,150,200)"
        ) from None
    if not numbers or any(n < 1 for n in numbers):
        raise click.BadParameter(f"{value!r}: every {what} must be at least 1")
    if len(set(numbers)) != len(numbers):
        raise click.BadParameter(f"{value!r} lists a {what} twice")
    return numbers


def _choice_list(choices):
    def callback(ctx, param, value):
        items = [v.strip() for v in str(value).split(",") if v.strip()]
        bad = [v for v in items if v not in choices]
        if not items or bad:
            raise click.BadParameter(
                f"{value!r}: choose a comma-separated subset of {', '.join(choices)}"
            )
        if len(set(items)) != len(items):
            raise click.BadParameter(f"{value!r} lists an entry twice")
        return items

    return callback


def _at_least_one(ctx, param, value):
    if value is not None and value < 1:
        raise click.BadParameter(f"must be at least 1, got {value}")
    return value


@click.command(
    "bench",
    epilog="""\b
Examples:
  jcmm-viz bench recordings/sample.avi
  jcmm-viz bench recordings/sample.avi a/clip.avi b/clip.avi --repeats 3 --spf-frames 50
  jcmm-viz bench clip.avi --particles 50,100 --algorithms jcmm --presets robust
  jcmm-viz bench clip.avi --frames 0:100 --jobs 2 --out bench-out/
  jcmm-viz bench out/clip.json --views 1,2,3 --algorithms jcmm --presets robust -n 100

\b
Writes DIR/<preset>/tables.md (printed too), results.json, bench_time.png and
bench_error_<clip>.png for each preset. Times are medians over the repeats, each
repeat a fresh worker process; with --jobs > 1 the runs share the cores, so use
--jobs 1 for the times that matter (the accuracy does not change).
""",
)
@click.argument("clips", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--particles",
    "-n",
    default=DEFAULT_PARTICLES,
    show_default=True,
    metavar="N,N,...",
    callback=_int_list,
    help="Particles per joint N, comma-separated (the paper: 50,100,150,200).",
)
@click.option(
    "--algorithms",
    default="jcmm,spf",
    show_default=True,
    metavar="ALG,...",
    callback=_choice_list(("jcmm", "spf")),
    help="jcmm (joint chain, K*N particles) and/or spf (N^K combinations).",
)
@click.option(
    "--presets",
    default="paper,robust",
    show_default=True,
    metavar="PRESET,...",
    callback=_choice_list(tuple(PRESETS)),
    help="Tracker presets; the tables are written per preset.",
)
@click.option(
    "--repeats",
    "-r",
    type=INTEGER,
    default=3,
    show_default=True,
    callback=_at_least_one,
    help="Timed runs per setting, each in a fresh process; times are their median.",
)
@click.option(
    "--jobs",
    "-j",
    type=INTEGER,
    default=1,
    show_default=True,
    callback=_at_least_one,
    help="Worker processes running at once.",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(path_type=Path),
    default=Path("bench-out"),
    show_default=True,
    callback=output_folder,
    help="Output folder (a sub-folder per preset).",
)
@click.option(
    "--frames",
    "frame_range",
    callback=_frame_range,
    metavar="A:B",
    help="Track frames A..B-1 of every clip (default: all); every clip must have them.",
)
@click.option(
    "--spf-frames",
    type=INTEGER,
    callback=_at_least_one,
    metavar="M",
    help="Track SPF on the first M frames of the range only (N^K combinations per frame).",
)
@click.option(
    "--views",
    "view_counts",
    metavar="K,K,...",
    callback=_int_list,
    help="Track each (multi-view) clip with its first K views, for each K: the tables per view "
    "count show what each camera adds. Default: every view of each clip.",
)
@click.option(
    "--seed", type=INTEGER, default=0, show_default=True, callback=knob_callback("seed"),
    help="Tracker seed.",
)  # fmt: skip
@click.option(
    "--plots",
    type=click.Choice(["auto", "matplotlib", "opencv"]),
    default="auto",
    show_default=True,
    help="Plot backend: matplotlib when installed (auto), else drawn with OpenCV.",
)
@report_errors
def bench(
    clips,
    particles,
    algorithms,
    presets,
    repeats,
    jobs,
    out_dir,
    frame_range,
    spf_frames,
    seed,
    view_counts,
    plots,
) -> None:
    """Track every CLIP with every preset, algorithm and N, REPEATS times, and write the
    paper's Tables 1-3 (JCMMPF accuracy by N, time per frame of JCMMPF and SPF, their
    accuracy side by side) with the paper's figures beside ours, results.json and plots."""
    from jcmm_viz import bench as lib
    from jcmm_viz.outputs import write_text
    from jcmm_viz.parts import tracked_joints
    from jcmm_viz.pipeline import clip_config

    if plots == "matplotlib" and not lib.have_matplotlib():
        raise click.BadParameter("matplotlib is not installed", param_hint="--plots")
    # Check every clip before running anything: one-line errors, nothing half-written.
    infos: dict[str, dict] = {}
    tracked: dict[str, int] = {}
    inputs: list[Path] = []
    picks: dict[str, tuple[str, tuple[str, ...]]] = {}  # clip id -> (path, views)
    for path in clips:
        clip = load_clip_or_fail(path, None)
        inputs += [path, *clip.input_files]
        if str(path) in {p for p, _ in picks.values()}:
            raise click.BadParameter(f"{path} is given twice", param_hint="CLIP")
        names = tuple(v.name for v in clip.views)
        if view_counts and max(view_counts) > len(names):
            raise click.BadParameter(
                f"{path} has {len(names)} view{'s' * (len(names) > 1)}, fewer than "
                f"{max(view_counts)}",
                param_hint="--views",
            )
        chosen = [names[:k] for k in view_counts] if view_counts else [()]
        for views in chosen:
            picks[lib.clip_id(str(path), views)] = (str(path), views)
        key = lib.clip_id(str(path), chosen[0])
        start, stop = frame_bounds(frame_range, clip.frame_count, path)
        if clip.ground_truth_at(start) is None:
            raise CommandError(f"{path}: frame {start} has no ground truth to start from")
        parents = clip.skeleton.parents
        # as the presets apply to this clip: a root that moves is tracked too
        applied = clip_config(PRESETS[presets[0]], clip)
        k = len(tracked_joints(clip.skeleton, applied.track_root))
        if "spf" in algorithms:
            for preset_name, n in itertools.product(presets, particles):
                check_spf(preset(preset_name, particles=n, algorithm="spf"), clip, path)
        for algorithm, preset_name, n in itertools.product(algorithms, presets, particles):
            cfg = preset(preset_name, particles=n, algorithm=algorithm)
            check_memory(cfg, clip, path)
        spf_stop = min(stop, start + spf_frames) if spf_frames else stop
        for views in chosen:
            key = lib.clip_id(str(path), views)
            infos[key] = dict(
                joint=lib.focus_joint(clip.skeleton.joints, parents),
                tracked=k,
                start=start,
                stop=stop,
                spf_stop=spf_stop,
            )
            tracked[key] = k
    labels = list(lib.clip_labels(list(infos)).values())
    pools = {"pooled" + lib._split_clip_id(key)[1] for key in infos}
    names = ["tables.md", "results.json", "bench_time.png"] + [
        f"bench_error_{label}.png" for label in [*labels, *pools]
    ]
    check_outputs(
        inputs=inputs,
        extra=[
            Output(out_dir / preset_name / name, "--out", through=False, parents=True)
            for preset_name in presets
            for name in names
        ],
    )
    tasks = lib.schedule(
        lib.Task(
            picks[key][0],
            None,
            preset_name,
            algorithm,
            n,
            info["start"],
            info["spf_stop"] if algorithm == "spf" else info["stop"],
            repeat,
            seed,
            picks[key][1],
        )
        for repeat in range(repeats)
        for key, info in infos.items()
        for preset_name in presets
        for algorithm in algorithms
        for n in particles
    )

    def progress(done, total, task, m):
        click.echo(
            f"[{done}/{total}] {task.label()}: {m.tracking_median_ms:.2f} ms/frame, "
            f"decode {m.decode_ms:.2f}",
            err=True,
        )

    try:
        with DeferredStop(at_once=True):  # no frame boundary here: the workers are killed
            measurements = lib.run_tasks(tasks, jobs, progress)
    except KeyboardInterrupt as exc:
        click.echo("interrupted: nothing written", err=True)
        sys.exit(exit_code_of(exc))
    settings = lib.collect(measurements, tracked)
    header = {
        "command": shlex.join(
            ["jcmm-viz", *sys.argv[1:]] if Path(sys.argv[0]).name == "jcmm-viz" else sys.argv
        ),
        "machine": lib.machine_info(),
        "repeats": repeats,
        "jobs": jobs,
        "seed": seed,
        "particles": particles,
        "algorithms": algorithms,
        "spf_frames": spf_frames,
    }
    notes = [
        f"Repeats: {repeats} (each a fresh process; times are medians), jobs: {jobs}, seed "
        f"{seed}. Machine: {header['machine']['nproc']} CPUs, {header['machine']['cpu']}; "
        f"Python {header['machine']['python']}, numpy {header['machine']['numpy']}, numba "
        f"{header['machine']['numba']}, OpenCV {header['machine']['opencv']}."
    ]
    for preset_name in presets:
        chosen = [s for s in settings if s.preset == preset_name]
        blocks, by_clip = lib.make_blocks(chosen, infos)
        target = out_dir / preset_name
        target.mkdir(parents=True, exist_ok=True)
        text = lib.render_tables(preset_name, blocks, particles, notes)
        write_text(target / "tables.md", text)
        document = lib.results_document(preset_name, blocks, by_clip, header)
        write_text(target / "results.json", json.dumps(document, indent=1, allow_nan=False) + "\n")
        images = lib.save_plots(target, preset_name, blocks, by_clip, plots)
        click.echo(text)
        click.echo(
            f"wrote {target / 'tables.md'}, {target / 'results.json'}, "
            + ", ".join(str(p) for p in images)
        )
