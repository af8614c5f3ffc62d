"""``jcmm-viz track``: track a clip and print a table like the paper's Table 1."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from jcmm_viz.cli import exits
from jcmm_viz.cli.options import (
    RUN_STOPS,
    ClipSource,
    DeferredStop,
    check_sizes,
    clip_notes,
    config_from_options,
    exit_code_of,
    frame_memory_option,
    listed,
    metrics_option,
    open_trajectory,
    per_frame_options,
    recheck_sizes,
    report_errors,
    stop_message,
    tracker_options,
)
from jcmm_viz.cli.outputs import CommandError, check_outputs

__all__ = ["track", "format_table", "progress_observer", "write_metrics"]


def format_table(result, clip=None) -> str:
    """The run's settings, then :func:`jcmm_viz.metrics.format_joint_table`, the lost frames
    (:func:`jcmm_viz.lost.format_lost_lines`: per joint how many, the first, the median ESS)
    and the time. Without ground truth after the start frame the accuracy table would be
    empty: one line says so and the lost frames and ESS are what is printed."""
    from jcmm_viz.lost import format_lost_lines
    from jcmm_viz.metrics import format_joint_table, format_time_per_frame

    cfg = result.config
    name = clip.title if clip is not None else ""
    ms = result.ms_per_frame
    summary = result.metrics.summary()
    lost = getattr(result, "lost", None)
    lines = [
        f"{name}  algorithm={cfg.algorithm} preset={cfg.preset} N={cfg.particles} "
        f"seed={cfg.seed} frames={result.frames}",
    ]
    if summary or lost is None:
        lines.append(format_joint_table(summary))
    else:
        lines.append("no ground truth after the start frame: no accuracy figures")
    if lost is not None:
        lines.append("lost frames (found from the tracker's evidence, not the ground truth):")
        lines += ["  " + line for line in format_lost_lines(lost.summary())]
    lines.append(
        format_time_per_frame(ms["tracking"], ms["total"], getattr(result, "background_s", 0.0))
    )
    return "\n".join(lines)


def progress_observer(total: int, label: str = "tracking"):
    """A progress bar on a terminal; ``None`` (nothing) otherwise."""
    if not sys.stderr.isatty():
        return None
    bar = click.progressbar(length=total, label=label, file=sys.stderr)
    bar.__enter__()

    def observer(event, image):
        bar.update(1)
        if bar.pos >= total:
            bar.__exit__(None, None, None)

    observer.close = lambda: bar.__exit__(None, None, None)  # type: ignore[attr-defined]
    return observer


def write_metrics(path: Path, document: dict) -> None:
    """Write the metrics JSON: a regular file through a temporary file renamed into place, a
    character device or a FIFO straight through (jcmm_viz.outputs.write_text)."""
    from jcmm_viz.outputs import write_text

    try:
        write_text(path, json.dumps(document, indent=2, allow_nan=False, default=float) + "\n")
    except (OSError, ValueError) as exc:
        raise CommandError(
            f"{path}: cannot write metrics ({getattr(exc, 'strerror', None) or exc})"
        ) from None


@click.command(
    epilog="""\b
Examples:
  jcmm-viz track recordings/sample.avi
  jcmm-viz track clip.avi --preset paper --particles 200 --metrics out.json
  jcmm-viz track clip.avi --algorithm spf -n 30 --frames 0:100
  jcmm-viz track trial.json --views C2,C1       # a jcmm-clip/2 sidecar
  jcmm-viz track clip.avi --camera C1.cal       # HumanEva-I calibration
  jcmm-viz track "S2/Image_Data/Gestures_1_(C1).avi" --views C1,C2,C3   # HumanEva-I in place
  jcmm-viz track clip.avi --trajectory run.csv --fail-on-lost
  jcmm-viz track demo.json --frame-memory 0     # 1080p views: the least memory
"""
)
@click.argument("clip", type=click.Path(dir_okay=False, path_type=Path))
@tracker_options
@metrics_option
@per_frame_options
@frame_memory_option
@report_errors
def track(
    source: ClipSource,
    frame_range,
    metrics_path,
    trajectory,
    fail_on_lost,
    frame_memory,
    **options,
) -> None:
    """Track CLIP (video + JSON sidecar, or the sidecar of a multi-view clip, tracked with
    every view; --views picks some) and print the accuracy table and the lost frames."""
    from jcmm_viz.lost import LostDetector
    from jcmm_viz.pipeline import run, timed_background_pass

    config = config_from_options(options)
    lost = LostDetector(config)
    with DeferredStop() as stop:
        with stop.preparing("interrupted after 0 frames"):
            bundle, start, stop_frame = source.load(frame_range)
            check_sizes([config], bundle, source.path)
            check_outputs(inputs=bundle.input_files)
            # nothing here shows the video: each view is decoded once, by this pass
            backgrounds, kept, background_s = timed_background_pass(
                bundle, config, keep=(start, stop_frame), keep_bytes=frame_memory
            )
            recheck_sizes([config], bundle, source.path)
            clip_notes(config, bundle)  # after the pass, which looks where the truth cannot
        writer = open_trajectory(trajectory, lost)
        progress = progress_observer(stop_frame - start)
        observers = [stop] + ([writer] if writer else []) + ([progress] if progress else [])
        result = run(
            bundle,
            config,
            start=start,
            stop=stop_frame,
            observers=observers,
            catch=RUN_STOPS,
            lost=lost,
            backgrounds=backgrounds,
            background_s=background_s,
            level_frames=True,
            kept=kept,
        )
        if progress is not None:
            progress.close()
        stopped = result.interrupted
        if result.frames or stopped is None:
            # a second signal waits for the files that keep what was tracked
            with stop.writing(listed(metrics_path, trajectory)):
                click.echo(format_table(result, bundle))
                if metrics_path is not None:
                    write_metrics(metrics_path, result.as_dict(bundle.title))
                if writer is not None:
                    click.echo(f"wrote {writer.close()} ({writer.rows} rows)")
    if result.frames == 0 and stopped is not None:  # nothing tracked: nothing written
        if isinstance(stopped, KeyboardInterrupt):
            click.echo("interrupted after 0 frames", err=True)
            sys.exit(exit_code_of(stopped))
        raise CommandError(stop_message(stopped))
    if isinstance(stopped, KeyboardInterrupt):
        click.echo(f"interrupted after {result.frames} frames", err=True)
        sys.exit(exit_code_of(stopped))
    if stopped is not None:
        wrote = f"; wrote {metrics_path}" if metrics_path is not None else ""
        raise CommandError(f"{stop_message(stopped)} (stopped after {result.frames} frames{wrote})")
    if fail_on_lost and lost.any_lost:
        sys.exit(exits.TRACKING_LOST)
