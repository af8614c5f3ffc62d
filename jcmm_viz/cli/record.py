"""``jcmm-viz CLIP`` (the default command): track CLIP and record the run for the Rerun viewer.

The recording is written frame by frame under a temporary name beside the target and renamed
at the end; an error or Ctrl-C part-way still leaves a valid ``.rrd`` with every frame
processed. See docs/recording.md for what the recording holds.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from jcmm_viz.cli.options import (
    LOST_EXIT,
    DeferredCtrlC,
    check_spf,
    config_from_options,
    frame_bounds,
    load_clip_or_fail,
    open_trajectory,
    per_frame_options,
    report_errors,
    tracker_options,
)
from jcmm_viz.cli.track import format_table
from jcmm_viz.errors import JcmmError

__all__ = ["record", "INTERRUPTED_EXIT"]

#: Exit status after Ctrl-C (128 + SIGINT), as shells report it.
INTERRUPTED_EXIT = 130


def _progress(total: int, label: str):
    try:
        from jcmm_viz.cli.track import progress_observer
    except ImportError:  # pragma: no cover
        return None
    return progress_observer(total, label)


def _target(clip_path: Path, output: Path | None, bundle) -> Path:
    target = output if output is not None else clip_path.with_suffix(".rrd")
    videos = [view.video_path for view in bundle.views]
    inputs = {Path(p).resolve() for p in [*videos, bundle.video_path, bundle.sidecar_path]}
    if target.resolve() in inputs:
        raise click.BadParameter(
            f"{target} is an input of the clip; choose another output", param_hint="-o"
        )
    return target


def _size(path: Path) -> str:
    try:
        return f"{path.stat().st_size / 2**20:.1f} MiB"
    except OSError:
        return "?"


@click.command(
    epilog="""\b
Examples:
  jcmm-viz recordings/sample.avi                 # writes recordings/sample.rrd
  jcmm-viz clip.avi -o /tmp/run.rrd --particles 200 --no-video
  jcmm-viz clip.avi --spawn                      # watch it live in the Rerun viewer
  jcmm-viz clip.avi --compare -n 50              # JCMMPF and SPF side by side
  jcmm-viz clip.avi --trajectory run.csv --fail-on-lost   # per-frame CSV; exit 3 if lost
  rerun recordings/sample.rrd                    # open a recording later
"""
)
@click.argument("clip", type=click.Path(dir_okay=False, path_type=Path))
@tracker_options
@click.option(
    "-o",
    "--output",
    type=click.Path(path_type=Path),
    help="Write the recording here (default: CLIP with the suffix .rrd, beside it).",
)
@click.option("--no-video", is_flag=True, help="Leave the video frames out (a much smaller file).")
@click.option("--spawn", is_flag=True, help="Also open a Rerun viewer and stream to it live.")
@click.option(
    "--connect",
    metavar="URL",
    help="Also stream live to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy.",
)
@click.option(
    "--compare",
    is_flag=True,
    help="Track with JCMMPF and SPF into one recording (roots jcmm/ and spf/), shown side by side.",
)
@click.option(
    "--redact",
    is_flag=True,
    help="Leave the command line and the working directory out of the recording (the clip "
    "is then stored by file name only).",
)
@per_frame_options
@report_errors
def record(
    clip: Path,
    sidecar,
    views,
    camera,
    keep_first_frames,
    joint_map,
    frame_range,
    output,
    no_video,
    spawn,
    connect,
    compare,
    redact,
    trajectory,
    fail_on_lost,
    **options,
) -> None:
    """Track CLIP and write a Rerun recording of everything the tracker did (CLIP.rrd).

    Takes every option of `jcmm-viz track`. Open the result with `rerun CLIP.rrd`.
    """
    from jcmm_viz.lost import LostDetector
    from jcmm_viz.pipeline import run
    from jcmm_viz.recording import Recorder, Recording, make_blueprint

    config = config_from_options(options)
    if compare and options.get("algorithm"):
        raise click.UsageError("--compare runs both algorithms; leave out --algorithm")
    if compare and trajectory is not None:
        raise click.UsageError("--trajectory writes one tracker's rows; leave out --compare")
    bundle = load_clip_or_fail(
        clip,
        sidecar,
        views=views,
        camera=camera,
        keep_first_frames=keep_first_frames,
        joint_map=joint_map,
    )
    start, stop = frame_bounds(frame_range, bundle.frame_count, clip)
    target = _target(clip, output, bundle)
    if compare:
        configs = [
            ("jcmm", config.replace(algorithm="jcmm")),
            ("spf", config.replace(algorithm="spf")),
        ]
    else:
        configs = [("", config)]
    for _, cfg in configs:
        check_spf(cfg, bundle.skeleton)
    detectors = [LostDetector(cfg) for _, cfg in configs]
    writer = open_trajectory(trajectory, detectors[0])

    recording = Recording(
        target,
        blueprint=make_blueprint(bundle, [root for root, _ in configs], fps=bundle.fps),
        spawn=spawn,
        connect=connect,
        recording_name=Path(bundle.video_path).name,
    )
    results = []
    with recording, DeferredCtrlC() as ctrl_c:
        for i, (root, cfg) in enumerate(configs):
            with Recorder(
                recording,
                bundle,
                cfg,
                video=not no_video,
                root=root,
                shared=i == 0,
                command=["jcmm-viz", *sys.argv[1:]],  # as typed, not python -m ...
                redact=redact,
                lost=detectors[i],
            ) as recorder:
                label = f"recording {root or cfg.algorithm}"
                progress = _progress(stop - start, label)
                observers = [ctrl_c, recorder] + ([writer] if writer else [])
                observers += [progress] if progress else []
                result = run(
                    bundle,
                    cfg,
                    start=start,
                    stop=stop,
                    observers=observers,
                    catch=(KeyboardInterrupt, JcmmError),
                    lost=detectors[i],
                )
                if progress is not None:
                    progress.close()
                recorder.finish(result)
            results.append((root, result))
            if result.interrupted is not None:
                break
    path = recording.path
    for warning in recording.warnings:
        click.echo(f"warning: {warning}", err=True)

    for root, result in results:
        if root:
            click.echo(f"[{root}/]")
        click.echo(format_table(result, bundle))
    click.echo(f"wrote {path} ({_size(path)})")
    if writer is not None:
        click.echo(f"wrote {writer.close()} ({writer.rows} rows)")
    root, last = results[-1]
    stopped = last.interrupted
    if isinstance(stopped, KeyboardInterrupt):
        where = f" ({root})" if root else ""
        click.echo(f"interrupted after {last.frames} frames{where}; wrote {path}", err=True)
        sys.exit(INTERRUPTED_EXIT)
    if stopped is not None:
        raise click.ClickException(f"{stopped} (stopped after {last.frames} frames; wrote {path})")
    if fail_on_lost and any(d.any_lost for d in detectors):
        sys.exit(LOST_EXIT)
