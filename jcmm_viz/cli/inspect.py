"""``jcmm-viz inspect REC.rrd``: what a recording was made from, without tracking anything.

Prints the command line, the clip (file names, paths, SHA-256 digests, the ``synth``
provenance of a rendered clip), the software versions, and per run the tracker
configuration (seed included), the frames, the metrics and the lost frames. ``--json`` prints
the same as one JSON object. Reads the recording with :mod:`jcmm_viz.rrd`: the tracker is
not imported. See docs/bug-reports.md.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shlex
import time
from pathlib import Path
from typing import Any

import click

from jcmm_viz.cli.options import report_errors
from jcmm_viz.cli.outputs import CommandError

__all__ = ["inspect", "open_or_fail", "CannotRead", "describe"]

#: Version fields shown on the first software line (the platform gets its own).
_SOFTWARE = ("jcmm_viz", "rerun_sdk", "numpy", "opencv", "numba", "python")


class CannotRead(CommandError):
    """A recording that cannot be read or used: one line, exit status 2."""

    exit_code = 2


def open_or_fail(path: Path):
    from jcmm_viz.rrd import RecordingReadError, open_recording

    try:
        return open_recording(path)
    except RecordingReadError as exc:
        raise CannotRead(str(exc)) from None


def _clean(value: Any) -> Any:
    """JSON-safe: NaN and infinities as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def _bvh(synth: dict | None) -> dict | None:
    """The BVH file a ``synth --bvh`` clip came from, if its sidecar names it."""
    if not synth:
        return None
    bvh = synth.get("bvh")
    if isinstance(bvh, dict):
        return bvh
    if isinstance(bvh, str):
        return {"file": bvh}
    return None


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_whole(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _regenerate(synth: dict | None, video: str | None, sidecar: str | None = None) -> str | None:
    """The ``jcmm-viz synth`` command line that renders the clip again, if it is known (a
    multi-view clip: ``--views N`` and the sidecar's name, which its videos are named by)."""
    if not synth or not {"seed", "noise", "frames"} <= synth.keys():
        return None
    # The block is the sidecar's: a command is given only for values synth itself writes.
    if not (_is_whole(synth["seed"]) and _is_whole(synth["frames"])):
        return None
    if not _is_number(synth["noise"]):
        return None
    rendered_views = synth.get("views")
    count = len(rendered_views) if isinstance(rendered_views, list) else 1
    if count > 1:
        name = Path(sidecar).stem if sidecar else "clip"
    else:
        name = Path(video).stem if video else "clip"
    args = ["jcmm-viz", "synth", "OUT_DIR", "--frames", str(synth["frames"])]
    args += ["--seed", str(synth["seed"]), "--noise", f"{synth['noise']:g}"]
    motion = synth.get("motion")
    if motion == "external":
        bvh = _bvh(synth)
        if bvh is None or not bvh.get("file"):
            return None
        args += ["--bvh", str(bvh["file"])]
        if bvh.get("start_s"):
            if not _is_number(bvh["start_s"]):
                return None
            args += ["--bvh-start", f"{bvh['start_s']:g}"]
    elif motion:
        args += ["--motion", str(motion)]
    body = synth.get("body")
    if isinstance(body, dict) and body.get("motion") in ("lunge", "mocap"):
        args += ["--body", body["motion"]]
    if count > 1:
        args += ["--views", str(count)]
    args += ["--name", name]
    return shlex.join(args)


def _loaded_with(clip: dict) -> list[str] | None:
    """The options that chose the clip's views and frames, as command-line options (None:
    recorded before they were stored)."""
    if "view_names" not in clip:
        return None
    out = []
    if clip.get("views_chosen"):
        out += ["--views", ",".join(clip["views_chosen"])]
    if clip.get("camera_cal"):
        out += ["--camera", clip["camera_cal"]]
    if clip.get("keep_first_frames"):
        out += ["--keep-first-frames"]
    if clip.get("joint_map"):
        out += ["--joint-map", clip["joint_map"]]
    return out


def _lost_by_error(recorded, root: str, joints: list[str]) -> dict[str, list[int]]:
    """Per joint, the frames whose recorded 3D error is over the metrics' lost threshold."""
    from jcmm_viz.metrics import LOST_THRESHOLD_MM

    out = {}
    for joint in joints:
        frames, errors = recorded.errors_3d(root, joint)
        if frames:
            out[joint] = [f for f, e in zip(frames, errors, strict=True) if e > LOST_THRESHOLD_MM]
    return out


def _of_run(name: str, root: str, runs) -> bool:
    """Whether the property ``name`` belongs to the run ``root`` (``x_jcmm`` to ``jcmm/``)."""
    if root:
        return name.endswith(f"_{root}")
    return not any(r.root and name.endswith(f"_{r.root}") for r in runs)


def describe(recorded) -> dict[str, Any]:
    """Everything ``inspect`` prints, as one JSON-ready dict."""
    clip = recorded.prop("clip") or {}
    command = recorded.prop("command")
    synth = recorded.synth
    start = recorded.start_time_ns
    runs = []
    for run in recorded.runs:
        result = run.result or {}
        lost = recorded.lost(run.root)
        lost_props = {
            name: values
            for name, values in recorded.properties.items()
            if "lost" in name and _of_run(name, run.root, recorded.runs)
        }
        frames = run.frames
        runs.append(
            {
                "root": run.root,
                "tracker": run.tracker,
                "applied": run.applied or None,
                "frames": {
                    "first": frames[0] if frames else None,
                    "last": frames[-1] if frames else None,
                    "count": len(frames),
                    "of": clip.get("frame_count"),
                },
                "interrupted": result.get("interrupted"),
                "metrics": result.get("metrics"),
                "ms_per_frame": (
                    {
                        "tracking": result.get("ms_tracking"),
                        "total": result.get("ms_total"),
                        "background_s": result.get("background_s", 0.0),
                    }
                    if "ms_tracking" in result
                    else None
                ),
                "lost": (lost or None) if not lost_props else {**(lost or {}), **lost_props},
                "lost_by_ground_truth": _lost_by_error(
                    recorded, run.root, list(clip.get("joints") or [])
                ),
                "lossless_estimates": run.lossless,
            }
        )
    return _clean(
        {
            "recording": {
                "path": str(recorded.path),
                "size_bytes": recorded.size,
                "recording_id": recorded.recording_id,
                "name": recorded.name,
                "start_time": (
                    time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(start / 1e9)) if start else None
                ),
            },
            "command": command,
            "clip": clip or None,
            "views": [dataclasses.asdict(view) for view in recorded.views],
            "loaded_with": _loaded_with(clip),
            "synth": synth,
            "bvh": _bvh(synth),
            "regenerate": _regenerate(synth, clip.get("video"), clip.get("sidecar")),
            "software": recorded.prop("software"),
            "runs": runs,
        }
    )


def _image_sizes(clip: dict, views: list[dict]) -> str:
    """The clip's image size, or each size and its views where the views' sizes differ."""
    sizes: dict[str, list[str]] = {}
    for view in views:
        if view.get("image_size"):
            sizes.setdefault(view["image_size"], []).append(view["name"])
    if len(sizes) > 1:
        return ", ".join(f"{size} ({', '.join(names)})" for size, names in sizes.items())
    return "x".join(map(str, clip.get("image_size", [])))


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "on" if v else "off"
    if isinstance(v, list):
        return "x".join(map(str, v))
    return repr(v) if isinstance(v, float) else str(v)  # repr: the exact value


def _metrics_table(metrics: dict) -> str:
    from jcmm_viz.metrics import JointMetrics, format_joint_table

    def metric(d: dict) -> JointMetrics:
        nan = float("nan")
        return JointMetrics(
            mean=tuple(nan if v is None else v for v in d["mean"]),
            std=tuple(nan if v is None else v for v in d["std"]),
            **{k: nan if d[k] is None else d[k] for k in ("mean_3d", "max_3d", "mean_px")},
            lost_fraction=d["lost_fraction"],
            frames=d["frames"],
        )

    return format_joint_table({joint: metric(d) for joint, d in metrics.items()})


def _frame_list(frames: list[int]) -> str:
    from jcmm_viz.rrd import frame_ranges

    if not frames:
        return "none"
    return f"{frame_ranges(frames)} ({len(frames)} frame{'s' if len(frames) > 1 else ''})"


def format_text(info: dict[str, Any], summaries: dict[str, str | None]) -> str:
    rec, clip, synth = info["recording"], info["clip"] or {}, info["synth"]
    size = f"{rec['size_bytes'] / 2**20:.1f} MiB"
    lines = [f"{rec['path']}: a jcmm-viz recording ({size}), recording id {rec['recording_id']}"]
    if rec["start_time"]:
        lines.append(f"  started {rec['start_time']}, named {rec['name']!r}")
    lines += ["", "command"]
    command = info["command"]
    if not command:
        lines.append("  not recorded")
    elif command.get("redacted"):
        lines.append("  left out (recorded with --redact): no command line, no working directory")
    else:
        lines.append(f"  {command.get('command_line', '?')}")
        lines.append(f"  in {command.get('cwd', '?')}")
    lines += ["", "clip"]
    for kind in ("video", "sidecar"):
        path = clip.get(f"{kind}_path")
        where = f"  (path {path})" if path and path != clip.get(kind) else ""
        lines.append(f"  {kind:<8} {clip.get(kind, '?')}{where}")
        lines.append(f"  {'':<8} sha256 {clip.get(f'{kind}_sha256', '?')}")
    views = info.get("views") or []
    if len(views) > 1 or any(v["name"] != "camera" for v in views):
        lines.append(f"  views    {len(views)}, in this order:")
        width = max(len(v["name"]) for v in views)
        for view in views:
            where = f"  (path {view['video_path']})" if view["video_path"] != view["video"] else ""
            size = f"  {view['image_size']}" if view.get("image_size") else ""
            lines.append(f"    {view['name']:<{width}}  {view['video']}{size}{where}")
            lines.append(f"    {'':<{width}}  sha256 {view['sha256']}")
    for key, name in (("camera_cal", "camera"), ("joint_map", "joint map")):
        if clip.get(key):
            lines.append(f"  {name:<8} {clip[key]}")
            lines.append(f"  {'':<8} sha256 {clip.get(f'{key}_sha256', '?')}")
    loaded_with = info.get("loaded_with")
    if loaded_with is not None:
        shown = shlex.join(loaded_with) if loaded_with else "(no view or frame options)"
        lines.append(f"  loaded with {shown}")
    if clip:
        size = _image_sizes(clip, views)
        joints = ", ".join(clip.get("joints", []))
        lines.append(f"  {clip.get('frame_count')} frames at {clip.get('fps'):g} fps, {size}")
        lines.append(f"  joints {joints}")
    if synth is None:
        lines.append("  synth    not recorded (not a rendered clip, or recorded without it)")
    else:
        shown = ", ".join(
            f"{k} {_value(synth[k])}"
            for k in ("seed", "noise", "motion", "frames", "version")
            if k in synth
        )
        lines.append(f"  synth    {shown}")
        bvh = info["bvh"]
        if synth.get("motion") == "external":
            if bvh is None:
                lines.append("  bvh      not recorded (the sidecar does not name the BVH file)")
            else:
                lines.append(
                    "  bvh      "
                    + ", ".join(f"{k} {_value(v)}" for k, v in bvh.items() if v is not None)
                )
        if info["regenerate"]:
            lines.append(f"  regenerate: {info['regenerate']}")
    software = info["software"] or {}
    lines += ["", "software"]
    if software:
        lines.append("  " + ", ".join(f"{k} {software[k]}" for k in _SOFTWARE if k in software))
        if "platform" in software:
            lines.append(f"  platform {software['platform']}")
        if "cpu_kernels" in software:
            lines.append(f"  cpu kernels {software['cpu_kernels'] or 'none dispatched'}")
    else:
        lines.append("  not recorded")
    for run in info["runs"]:
        title = f"run {run['root']}/" if run["root"] else "run"
        tracker = run["tracker"]
        lines += ["", f"{title}: tracker configuration"]
        width = max(map(len, tracker), default=0)
        lines += [f"  {k:<{width}}  {_value(v)}" for k, v in tracker.items()]
        applied = dict(run.get("applied") or {})
        if applied:
            reason = applied.pop("reason", "")
            lines += [
                "",
                f"{title}: applied to this clip" + (f", because {reason}" if reason else ""),
            ]
            width = max(map(len, applied))
            lines += [f"  {k:<{width}}  {_value(v)}" for k, v in applied.items()]
        frames = run["frames"]
        lines += ["", f"{title}: frames"]
        if frames["count"]:
            of = f" of the clip's {frames['of']}" if frames["of"] is not None else ""
            lines.append(f"  {frames['first']}-{frames['last']}: {frames['count']} recorded{of}")
        else:
            lines.append("  none recorded")
        if run["interrupted"]:
            lines.append(f"  interrupted: {run['interrupted']}")
        lines += ["", f"{title}: metrics"]
        if run["metrics"] is not None:
            lines += ["  " + line for line in _metrics_table(run["metrics"]).splitlines()]
            ms = run["ms_per_frame"]
            if ms and ms["tracking"] is not None:
                from jcmm_viz.metrics import format_time_per_frame

                line = format_time_per_frame(ms["tracking"], ms["total"], ms.get("background_s"))
                lines.append(f"  {line}")
        else:
            text = summaries.get(run["root"])
            section = _accuracy_section(text)
            if section:
                lines.append("  not recorded as data; the summary's accuracy section:")
                lines += ["  " + line for line in section]
            else:
                lines.append("  not recorded")
        lines += ["", f"{title}: lost frames"]
        lost = run["lost"]
        if lost is None:
            lines.append("  not recorded (no lost-frame entity or property in the recording)")
        else:
            for name, frames_lost in lost.items():
                shown = _frame_list(frames_lost) if isinstance(frames_lost, list) else frames_lost
                lines.append(f"  {name}: {shown}")
        by_error = run["lost_by_ground_truth"]
        if by_error:
            lines.append("  by ground truth (3D error over 100 mm):")
            lines += [f"    {joint}: {_frame_list(f)}" for joint, f in by_error.items()]
        lines.append("")
        lines.append(
            f"{title}: estimates stored losslessly (float64): `jcmm-viz replay` can check a "
            "re-run bit for bit"
            if run["lossless_estimates"]
            else f"{title}: estimates stored as float32 only: `jcmm-viz replay` cannot check "
            "this recording"
        )
    return "\n".join(lines)


def _accuracy_section(text: str | None) -> list[str]:
    if not text or "## Accuracy" not in text:
        return []
    section = text.split("## Accuracy", 1)[1].split("\n## ", 1)[0]
    return [line for line in section.strip().splitlines() if line.startswith("|")]


@click.command(
    epilog="""\b
Examples:
  jcmm-viz inspect recordings/sample.rrd
  jcmm-viz inspect run.rrd --json | python -m json.tool
"""
)
@click.argument("recording", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print it all as one JSON object.")
@report_errors
def inspect(recording: Path, as_json: bool) -> None:
    """Print what RECORDING (a .rrd of `jcmm-viz CLIP`) was made from.

    The tracker configuration (seed included), the clip's files and SHA-256 digests (and how
    to render a synthetic clip again), the versions, the command line, the frames, the
    metrics and the lost frames. Tracks nothing. Exit status 2 when the file cannot be read.
    """
    from jcmm_viz.rrd import RecordingReadError

    recorded = open_or_fail(recording)
    try:  # the series are read as they are needed: a damaged one is found here
        info = describe(recorded)
        summaries = {
            run.root: recorded.summary_text(run.root) for run in recorded.runs if run.result is None
        }
    except RecordingReadError as exc:
        raise CannotRead(str(exc)) from None
    if as_json:
        click.echo(json.dumps(info, indent=2, allow_nan=False))
        return
    click.echo(format_text(info, summaries))
