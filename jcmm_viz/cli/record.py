"""``jcmm-viz CLIP`` (the default command): track CLIP and record the run for the Rerun viewer.

The output is checked before any work (:mod:`jcmm_viz.cli.outputs`). The recording is
written frame by frame under a temporary name beside the target and renamed at the end; an
error or a signal (SIGINT, SIGTERM, SIGHUP) part-way still leaves a valid ``.rrd`` with every
frame processed, and a run that stops before its first frame writes nothing. See
docs/recording.md.
"""

from __future__ import annotations

import stat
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
from jcmm_viz.cli.outputs import CommandError, Output, check_outputs, output_file_option
from jcmm_viz.cli.track import format_table, write_metrics

__all__ = ["record", "INTERRUPTED_EXIT"]

#: What record says when a signal stopped it before its first frame.
NOTHING_TRACKED = "interrupted after 0 frames; nothing written"

#: Exit status after Ctrl-C (128 + SIGINT); SIGTERM gives 143, SIGHUP 129 (cli/exits.py).
INTERRUPTED_EXIT = exits.interrupted()


def _progress(total: int, label: str):
    try:
        from jcmm_viz.cli.track import progress_observer
    except ImportError:  # pragma: no cover
        return None
    return progress_observer(total, label)


def _size(path: Path) -> str:
    """`` (12.3 MiB)`` for a regular file; nothing for a device or a FIFO."""
    try:
        info = path.stat()
    except OSError:
        return " (?)"
    return f" ({info.st_size / 2**20:.1f} MiB)" if stat.S_ISREG(info.st_mode) else ""


def _report(results, bundle, metrics_path, writer, recording: str = "") -> str:
    """Print each run's table (then ``recording``, the line saying it was written), write
    ``--metrics`` and close ``--trajectory``; returns `` and PATH`` for the metrics written
    (for the last line of a run stopped part-way)."""
    for root_name, result in results:
        if root_name:
            click.echo(f"[{root_name}/]")
        click.echo(format_table(result, bundle))
    if recording:
        click.echo(recording)
    wrote = ""
    if metrics_path is not None and results:
        write_metrics(metrics_path, _metrics_document(results, bundle.title))
        click.echo(f"wrote {metrics_path}")
        wrote = f" and {metrics_path}"
    if writer is not None:
        click.echo(f"wrote {writer.close()} ({writer.rows} rows)")
    return wrote


def _metrics_document(results, title: str) -> dict:
    """``--metrics``: one run's document as ``track`` writes it; with ``--compare`` one per
    root that ran (a run stopped part-way ends the list)."""
    if len(results) == 1 and not results[0][0]:
        return results[0][1].as_dict(title)
    return {root: result.as_dict(title) for root, result in results}


@click.command(
    epilog="""\b
Examples:
  jcmm-viz recordings/sample.avi                 # writes recordings/sample.rrd
  jcmm-viz clip.avi -o /tmp/run.rrd --particles 200 --no-video
  jcmm-viz clip.avi --spawn                      # watch it live in the Rerun viewer
  jcmm-viz clip.avi --compare -n 50              # JCMMPF and SPF side by side
  jcmm-viz clip.avi --trajectory run.csv --fail-on-lost   # per-frame CSV; exit 3 if lost
  jcmm-viz clip.avi --metrics run.json           # the accuracy as `jcmm-viz track` writes it
  rerun recordings/sample.rrd                    # open a recording later
"""
)
@click.argument("clip", type=click.Path(dir_okay=False, path_type=Path))
@tracker_options
@output_file_option(
    "-o",
    "--output",
    help="Write the recording here (default: CLIP with the suffix .rrd, beside it); a "
    "character device or a FIFO is written through.",
)
@click.option("--no-video", is_flag=True, help="Leave the video frames out (a much smaller file).")
@click.option(
    "--video-size",
    type=click.Choice(["level", "full"]),
    default="level",
    show_default=True,
    help="The video frames at the size the tracker scores them (--max-image-side; for large "
    "frames smaller and faster, each view decoded once) or at the camera's full size.",
)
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
@metrics_option
@per_frame_options
@frame_memory_option
@report_errors
def record(
    source: ClipSource,
    frame_range,
    output,
    no_video,
    video_size,
    spawn,
    connect,
    compare,
    redact,
    metrics_path,
    trajectory,
    fail_on_lost,
    frame_memory,
    **options,
) -> None:
    """Track CLIP and write a Rerun recording of everything the tracker did (CLIP.rrd).

    Takes every option of `jcmm-viz track`. Open the result with `rerun CLIP.rrd`.
    """
    config = config_from_options(options)
    if compare and options.get("algorithm"):
        raise click.UsageError("--compare runs both algorithms; leave out --algorithm")
    if compare and trajectory is not None:
        raise click.UsageError("--trajectory writes one tracker's rows; leave out --compare")
    with DeferredStop() as stop:
        try:
            _record(
                stop, source, frame_range, output, no_video, video_size, spawn, connect,
                compare, redact, metrics_path, trajectory, fail_on_lost, config, frame_memory,
            )  # fmt: skip
        except KeyboardInterrupt as exc:  # a signal that stopped at once (see DeferredStop)
            if stop.tracked:
                said = "interrupted before the recording was complete: nothing written"
            else:
                said = NOTHING_TRACKED
            click.echo(said, err=True)
            sys.exit(exit_code_of(exc))


def _record(
    stop, source, frame_range, output, no_video, video_size, spawn, connect, compare, redact,
    metrics_path, trajectory, fail_on_lost, config, frame_memory=None,
):  # fmt: skip
    from jcmm_viz.lost import LostDetector
    from jcmm_viz.pipeline import run, timed_background_pass
    from jcmm_viz.recording import Recorder, Recording, RecordingError, make_blueprint

    with stop.preparing(NOTHING_TRACKED):
        bundle, start, stop_frame = source.load(frame_range)
        target = output if output is not None else source.path.with_suffix(".rrd")
        beside_clip = Output(target, remedy="; --output PATH writes the recording elsewhere")
        check_outputs(inputs=bundle.input_files, extra=[] if output is not None else [beside_clip])
        if compare:
            configs = [
                ("jcmm", config.replace(algorithm="jcmm")),
                ("spf", config.replace(algorithm="spf")),
            ]
        else:
            configs = [("", config)]
        check_sizes([cfg for _, cfg in configs], bundle, source.path, command="record")
        detectors = [LostDetector(cfg) for _, cfg in configs]
        # Learnt once, for the tracker and for the recording that shows them (compare's two
        # algorithms share the configuration they come from). Without full-size video to show,
        # the frames the pass decodes are kept for tracking: each view is decoded once.
        level = no_video or video_size == "level"
        keep = (start, stop_frame) if level else None
        backgrounds, kept, background_s = timed_background_pass(
            bundle, config, keep=keep, keep_bytes=frame_memory
        )
        recheck_sizes([cfg for _, cfg in configs], bundle, source.path, command="record")
        clip_notes(config, bundle)  # after the pass, which looks where the ground truth cannot
    writer = open_trajectory(trajectory, detectors[0])

    # From here on, a second signal waits for the files that keep what was tracked
    with stop.writing(listed(target, metrics_path, trajectory)):
        recording = Recording(
            target,
            blueprint=make_blueprint(bundle, [root for root, _ in configs], fps=bundle.fps),
            spawn=spawn,
            connect=connect,
            recording_name=bundle.title,
            lazy=True,  # opened at the first frame: a run that fails before it writes nothing
        )
        results = []
        try:
            with recording:
                for i, (root, cfg) in enumerate(configs):
                    with Recorder(
                        recording,
                        bundle,
                        cfg,
                        video=not no_video,
                        video_size=video_size,
                        root=root,
                        shared=i == 0,
                        command=["jcmm-viz", *sys.argv[1:]],  # as typed, not python -m ...
                        redact=redact,
                        lost=detectors[i],
                        backgrounds=backgrounds,
                        clip_options=source.loading_options(),
                    ) as recorder:
                        label = f"recording {root or cfg.algorithm}"
                        progress = _progress(stop_frame - start, label)
                        observers = [stop, lambda event, image: recording.begin(), recorder]
                        observers += [writer] if writer else []
                        observers += [progress] if progress else []
                        with stop.tracking():  # a second signal stops a frame at once
                            result = run(
                                bundle,
                                cfg,
                                start=start,
                                stop=stop_frame,
                                observers=observers,
                                catch=RUN_STOPS,
                                lost=detectors[i],
                                backgrounds=backgrounds,
                                level_frames=level,
                                kept=kept,
                                # the first run's total holds the pass (compare's second shares it)
                                background_s=background_s if i == 0 else 0.0,
                            )
                        results.append((root, result))  # before finish, which can fail too
                        if progress is not None:
                            progress.close()
                        if result.frames or recording.begun:
                            recorder.finish(result)
                    if result.interrupted is not None:
                        break
        except RecordingError:
            if recording.failure is None:
                raise
        if recording.failure is not None:  # the file could not be written (a full disk)
            frames = max(result.frames for _, result in results) if results else 0
            if not frames:
                raise CommandError(recording.failure)
            _report(results, bundle, metrics_path, writer)
            raise CommandError(f"{recording.failure}; {frames} frames tracked, none kept")
        path = recording.close()
        for warning in recording.warnings:
            click.echo(f"warning: {warning}", err=True)

        root, last = results[-1]
        stopped = last.interrupted
        where = f" ({root})" if root else ""
        if path is None:  # stopped before the first frame: nothing written, the target untouched
            if isinstance(stopped, KeyboardInterrupt):
                click.echo(f"interrupted after 0 frames{where}; nothing written", err=True)
                sys.exit(exit_code_of(stopped))
            raise CommandError(
                stop_message(stopped) if stopped else "no frame tracked; nothing written"
            )
        wrote = f"; wrote {path}" + _report(
            results, bundle, metrics_path, writer, recording=f"wrote {path}{_size(path)}"
        )
        if isinstance(stopped, KeyboardInterrupt):
            click.echo(f"interrupted after {last.frames} frames{where}{wrote}", err=True)
            sys.exit(exit_code_of(stopped))
        if stopped is not None:
            raise CommandError(
                f"{stop_message(stopped)} (stopped after {last.frames} frames{wrote})"
            )
        if fail_on_lost and any(d.any_lost for d in detectors):
            sys.exit(exits.TRACKING_LOST)
