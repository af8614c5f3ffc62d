"""``jcmm-viz replay REC.rrd [CLIP]``: track the clip again as the recording did, and compare.

The recording's own tracker configuration (seed included) and frames are used; the clip
(default: the path stored in the recording, then the same path and the file name under the
recording's folder; a multi-view clip: its sidecar, which names every view's video) is loaded
as recorded (the same views in the same order, ``--keep-first-frames``, ``--joint-map``,
``--camera``) and must have the recorded SHA-256 digests (every view's video and background
file, the sidecar, the .cal and the joint map), or it is refused naming the file that
differs. Every frame's estimate is compared bit for bit with the recording's lossless
float64 copy (``<root>world/estimate:Estimate:xyz_f64``). Prints ``identical`` (exit 0), or the
first frame and joint that differ (exit 1); a recording or clip that cannot be replayed is one
line with exit status 2. A ``--compare`` recording replays both roots. See
docs/bug-reports.md.
"""

from __future__ import annotations

import dataclasses
import hashlib
import sys
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np

from jcmm_viz.cli.inspect import CannotRead, open_or_fail
from jcmm_viz.cli.options import DeferredStop, exit_code_of, report_errors
from jcmm_viz.rrd import HUMANEVA_SCHEMA

__all__ = [
    "replay",
    "config_from_recording",
    "knobs_added_since",
    "Difference",
    "find_clip",
    "check_digests",
    "check_views",
    "load_options",
    "compare_run",
    "StoppedReplay",
]

#: Versions, and the CPU's SIMD kernels, that can change the numbers (a replay under others
#: may differ).
_NUMERIC = ("jcmm_viz", "numpy", "numba", "opencv", "python", "cpu_kernels")


def config_from_recording(stored: dict):
    """The :class:`~jcmm_viz.config.TrackerConfig` a recording stored (``tracker``
    property), exactly; a knob added since the recording was made is what the tracker did
    before it existed (:func:`jcmm_viz.config.completed`, :func:`knobs_added_since`);
    :class:`CannotRead` when this jcmm-viz cannot rebuild it."""
    from jcmm_viz.config import TrackerConfig, completed

    stored, _ = completed(stored)
    fields = [f.name for f in dataclasses.fields(TrackerConfig)]
    unknown = sorted(set(stored) - set(fields))
    missing = [f for f in fields if f not in stored]
    if unknown or missing:
        what = []
        if unknown:
            what.append(f"options this jcmm-viz does not have: {', '.join(unknown)}")
        if missing:
            what.append(f"no value for: {', '.join(missing)}")
        raise CannotRead(f"the recording's tracker configuration has {'; '.join(what)}")
    defaults = TrackerConfig()
    values = {}
    for name in fields:
        value, default = stored[name], getattr(defaults, name)
        if isinstance(default, tuple):
            value = tuple(value)
        elif isinstance(default, bool):
            value = bool(value)
        elif isinstance(default, int):
            value = int(value)
        elif isinstance(default, float):
            value = float(value)
        values[name] = value
    try:
        return TrackerConfig(**values)
    except (ValueError, TypeError) as exc:
        raise CannotRead(f"the recording's tracker configuration is refused: {exc}") from None


def knobs_added_since(stored: dict) -> dict:
    """The knobs a recording's ``tracker`` property lacks because they were added since,
    each with the value it is replayed with (what the tracker did before it existed)."""
    from jcmm_viz.config import completed

    return completed(stored)[1]


def _candidates(stored: str | None, name: str | None, rec_dir: Path, cwd: str | None):
    out: list[Path] = []
    if stored:
        path = Path(stored)
        out.append(path)  # as stored: absolute, or relative to here
        if not path.is_absolute():
            if cwd:
                out.append(Path(cwd) / path)  # where it was recorded
            out.append(rec_dir / path)
    if name:
        out.append(rec_dir / name)
    seen, unique = set(), []
    for path in out:
        if str(path) not in seen:
            seen.add(str(path))
            unique.append(path)
    return unique


def _locate(recorded, path: str | None, name: str | None, what: str) -> Path:
    """A file the recording names (a view's video, the .cal, the joint map): where it was
    recorded, else beside the recording."""
    cwd = (recorded.prop("command") or {}).get("cwd")
    tried = _candidates(path, name, recorded.path.parent, cwd)
    found = [p for p in tried if p.is_file()]
    if not found:
        where = ", ".join(map(str, tried)) or f"(the recording names no {what})"
        raise CannotRead(
            f"cannot find the clip's {what} (tried {where}); it must travel with the recording"
        )
    return found[0]


def find_clip(recorded, clip: Path | None, sidecar: Path | None) -> tuple[Path | None, Path]:
    """The video and sidecar to replay: as given, else where the recording says. A
    ``jcmm-clip/2`` clip is its sidecar alone (video None): the sidecar names every view's
    video."""
    from jcmm_viz.clip import SCHEMA_2

    stored = recorded.clip
    cwd = (recorded.prop("command") or {}).get("cwd")
    rec_dir = recorded.path.parent
    multi = stored.get("schema") == SCHEMA_2
    if clip is not None and clip.suffix.lower() == ".json" and sidecar is None:
        if not multi:
            raise CannotRead(f"{clip}: give the video (its sidecar is found beside it)")
        if not clip.is_file():
            raise CannotRead(f"{clip}: sidecar not found")
        return None, clip
    if multi and clip is None and sidecar is None:
        return None, _locate(recorded, stored.get("sidecar_path"), stored.get("sidecar"), "sidecar")
    if clip is not None:
        video = clip
        if not video.is_file():
            raise CannotRead(f"{video}: video not found")
    else:
        tried = _candidates(stored.get("video_path"), stored.get("video"), rec_dir, cwd)
        found = [p for p in tried if p.is_file()]
        if not found:
            where = ", ".join(map(str, tried)) or "(the recording names no video)"
            raise CannotRead(
                f"cannot find the clip's video (tried {where}); give CLIP: the video and its "
                "sidecar must travel with the recording"
            )
        video = found[0]
    if sidecar is not None:
        if not sidecar.is_file():
            raise CannotRead(f"{sidecar}: sidecar not found")
        return (None if multi else video), sidecar
    tried = [video.with_suffix(".json")]
    if stored.get("schema") == HUMANEVA_SCHEMA:
        from jcmm_viz.humaneva import parse_trial_path

        trial = parse_trial_path(video)
        if trial is not None:
            tried.append(trial.c3d)  # the trial's own .c3d, in its tree
    if stored.get("sidecar"):
        tried.append(video.parent / stored["sidecar"])
    if clip is None:
        tried += _candidates(stored.get("sidecar_path"), stored.get("sidecar"), rec_dir, cwd)
    found = [p for p in tried if p.is_file()]
    if not found:
        raise CannotRead(
            f"cannot find the clip's sidecar (tried {', '.join(map(str, tried))}); give --sidecar"
        )
    return (None if multi else video), found[0]


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as stream:
            while block := stream.read(1 << 20):
                digest.update(block)
    except OSError as exc:
        raise CannotRead(f"{path}: cannot read: {exc.strerror or exc}") from None
    return digest.hexdigest()


def _differs(what: str, path: Path, got: str, want: str) -> str:
    return f"{what} {path} (SHA-256 {got[:12]}…, recorded {want[:12]}…)"


def _refuse(wrong: list[str]) -> None:
    if wrong:
        raise CannotRead(
            f"not the recorded clip: {' and '.join(wrong)} differs; refusing to replay"
        )


def check_digests(recorded, video: Path | None, sidecar: Path) -> None:
    """Refuse a clip whose files are not the recorded ones, naming which differs (before
    loading it: the sidecar, and the video given or found; the other views' videos are
    checked by :func:`check_views` once the clip names them)."""
    stored = recorded.clip
    wrong = []
    for kind, path in (("video", video), ("sidecar", sidecar)):
        if path is None:
            continue
        want = stored.get(f"{kind}_sha256")
        if want is None:
            raise CannotRead(f"{recorded.path}: records no SHA-256 of the clip's {kind}")
        got = _sha256(path)
        if got != want:
            wrong.append(_differs(f"the {kind}", path, got, want))
    _refuse(wrong)


def check_views(recorded, bundle) -> None:
    """Refuse a loaded clip whose views are not the recorded ones (names, order, each
    view's video and background file digests), naming the view and the file."""
    views = recorded.views
    if recorded.clip.get("view_names") is None:
        return  # recorded before the views were stored: the video's digest was checked
    names = [view.name for view in bundle.views]
    if names != [view.name for view in views]:
        raise CannotRead(
            f"the clip's views are {', '.join(names)}, the recording's "
            f"{', '.join(v.name for v in views)}; refusing to replay"
        )
    # Recorded before the backgrounds were digested: their files cannot be checked.
    digested_backgrounds = recorded.clip.get("view_background_sha256") is not None
    wrong = []
    for want, view in zip(views, bundle.views, strict=True):
        got = _sha256(Path(view.video_path))
        if got != want.sha256:
            wrong.append(
                _differs(f"view {view.name}'s video", Path(view.video_path), got, want.sha256)
            )
        if not digested_backgrounds:
            continue
        background = view.background_path
        if background is None and want.background_sha256:
            wrong.append(f"view {view.name}'s background (recorded with one, the clip has none)")
        elif background is not None and not want.background_sha256:
            wrong.append(f"view {view.name}'s background {background} (recorded without one)")
        elif background is not None:
            got = _sha256(Path(background))
            if got != want.background_sha256:
                wrong.append(
                    _differs(f"view {view.name}'s background", Path(background), got,
                             want.background_sha256)
                )  # fmt: skip
    _refuse(wrong)


def load_options(recorded) -> dict:
    """``load_clip``'s keywords as the recording stored them (``views``, ``camera``,
    ``keep_first_frames``, ``joint_map``); the ``.cal`` and the joint map are found where
    they were recorded (else beside the recording) and must have the recorded digests."""
    from jcmm_viz.clip import SCHEMA

    stored = recorded.clip
    views = stored.get("views_chosen")
    if views is None and stored.get("schema", SCHEMA) != SCHEMA:
        views = stored.get("view_names")  # the clip's views, in its order
    options = {
        "views": None if views is None else tuple(views),
        "keep_first_frames": bool(stored.get("keep_first_frames", False)),
        "camera": None,
        "joint_map": None,
    }
    wrong = []
    for key, name, what in (
        ("camera", "camera_cal", "camera (--camera)"),
        ("joint_map", "joint_map", "joint mapping (--joint-map)"),
    ):
        if not stored.get(name):
            continue
        path = _locate(recorded, stored[name], Path(stored[name]).name, what)
        got, want = _sha256(path), stored.get(f"{name}_sha256")
        if want is not None and got != want:
            wrong.append(_differs(f"the {what}", path, got, want))
        options[key] = path
    _refuse(wrong)
    return options


@dataclass(frozen=True)
class Difference:
    """Where a replay first departs from the recording."""

    frame: int
    joint: str | None
    recorded: np.ndarray | None
    replayed: np.ndarray | None
    note: str = ""

    def describe(self) -> str:
        if self.joint is None:
            return f"frame {self.frame}: {self.note}"

        def xyz(v: np.ndarray) -> str:
            return "(" + ", ".join(repr(float(c)) for c in v) + ")"

        gap = float(np.linalg.norm(self.replayed - self.recorded))
        return (
            f"frame {self.frame}, joint {self.joint}: recorded {xyz(self.recorded)}, "
            f"replayed {xyz(self.replayed)} mm ({gap:.3g} mm apart)"
        )


class StoppedReplay(KeyboardInterrupt):
    """Ctrl-C during :func:`compare_run`: ``frames``, the recorded frames compared (all of
    them identical, or the comparison would have ended there)."""

    def __init__(self, frames: list[int]) -> None:
        super().__init__()
        self.frames = frames

    @property
    def so_far(self) -> str:
        if not self.frames:
            return "no frame compared yet"
        first, last = self.frames[0], self.frames[-1]
        return f"frames {first}-{last} identical so far ({len(self.frames)} compared)"


def compare_run(
    clip,
    config,
    frames: np.ndarray,
    expected: np.ndarray,
    *,
    stop=None,
    backgrounds=None,
) -> Difference | None:
    """Track ``clip`` over the recorded frames and compare each estimate bit for bit.

    ``stop`` (a :class:`~jcmm_viz.cli.options.DeferredStop`) is asked at every frame
    boundary; a signal ends the comparison there (:class:`StoppedReplay`). ``backgrounds``:
    the foreground cue's, learnt by the caller (else here)."""
    from jcmm_viz.cli.track import progress_observer
    from jcmm_viz.errors import JcmmError
    from jcmm_viz.pipeline import track

    if not len(frames):
        return None
    row = {int(f): i for i, f in enumerate(frames)}
    joints = clip.skeleton.joints
    start, stop_frame = int(frames[0]), int(frames[-1]) + 1
    progress = progress_observer(stop_frame - start, "replaying")
    seen: set[int] = set()
    stream = track(clip, config, start=start, stop=stop_frame, backgrounds=backgrounds)
    try:
        for event, image in stream:
            if stop is not None:
                stop(event, image)
            if progress is not None:
                progress(event, image)
            i = row.get(event.frame)
            if i is None:
                continue
            seen.add(event.frame)
            want = expected[i]
            got = np.ascontiguousarray(event.estimate, dtype=np.float64)
            if got.shape != want.shape:
                return Difference(
                    event.frame,
                    None,
                    None,
                    None,
                    f"{got.shape[0]} joints, recorded {want.shape[0]}",
                )
            same = (got.view(np.uint64) == want.view(np.uint64)).all(axis=1)
            if not same.all():
                j = int(np.argmin(same))
                return Difference(event.frame, joints[j], want[j], got[j])
    except JcmmError as exc:
        after = max(seen) if seen else start - 1
        return Difference(after + 1, None, None, None, f"the replay failed: {exc}")
    except KeyboardInterrupt as exc:
        raise StoppedReplay(sorted(seen)) from exc
    finally:
        stream.close()
        if progress is not None:
            progress.close()
    missing = sorted(set(row) - seen)
    if missing:
        return Difference(
            missing[0], None, None, None, "recorded, but the replay has no such frame"
        )
    return None


def _version_warnings(recorded) -> list[str]:
    from jcmm_viz.recording import versions

    stored = recorded.prop("software") or {}
    now = versions()
    return [
        f"recorded with {name} {stored[name]}, replaying with {now[name]}: a difference may "
        "come from that"
        for name in _NUMERIC
        if name in stored and stored[name] != now.get(name)
    ]


@click.command(
    epilog="""\b
Examples:
  jcmm-viz replay bug.rrd                 # the clip where the recording says, or beside it
  jcmm-viz replay bug.rrd clip.avi        # this clip (its digests must match)
  jcmm-viz replay bug.rrd clip.avi --sidecar calib.json
  jcmm-viz replay bug.rrd trial.json      # a multi-view clip: its sidecar
"""
)
@click.argument("recording", type=click.Path(path_type=Path))
@click.argument("clip", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--sidecar",
    type=click.Path(dir_okay=False, path_type=Path),
    help="The clip's JSON sidecar (default: CLIP with .json, or the recorded name beside it).",
)
@report_errors
def replay(recording: Path, clip: Path | None, sidecar: Path | None) -> None:
    """Track CLIP again with RECORDING's configuration and seed; check every frame.

    CLIP defaults to the clip path stored in the recording (then that path, and the file
    name, under the recording's folder; a multi-view clip: its sidecar). The clip is loaded
    with the recorded views, in order, and the recorded --keep-first-frames, --joint-map and
    --camera. A clip whose SHA-256 differs from the recorded one is refused, naming the view's
    video or the sidecar. Prints `identical` and exits 0 when every
    estimate of every recorded frame is bit for bit the recorded one; otherwise prints the
    first frame and joint that differ and exits 1. Exit status 2: the recording or the clip
    cannot be replayed.
    """
    with DeferredStop() as stop:
        _replay(stop, recording, clip, sidecar)


def _replay(stop, recording: Path, clip: Path | None, sidecar: Path | None) -> None:
    from jcmm_viz.cli.options import check_spf, load_clip_or_fail
    from jcmm_viz.clip import SCHEMA
    from jcmm_viz.pipeline import timed_backgrounds
    from jcmm_viz.rrd import RecordingReadError

    with stop.preparing("interrupted: no frame compared yet"):
        recorded = open_or_fail(recording)
        for run in recorded.runs:
            if not run.lossless:
                raise CannotRead(
                    f"{recording}: {run.label} has no lossless estimates (recorded before jcmm-viz "
                    "stored them as float64), so a replay cannot be checked bit for bit"
                )
        configs = [(run, config_from_recording(run.tracker)) for run in recorded.runs]
        video, sidecar_path = find_clip(recorded, clip, sidecar)
        # A one-view clip's video is checked before loading; the views of a multi-view clip or
        # a HumanEva-I trial (CLIP may then be any view's video) once the clip names them.
        one_view = recorded.clip.get("schema", SCHEMA) == SCHEMA
        check_digests(recorded, video if one_view else None, sidecar_path)
        options = load_options(recorded)
        try:
            bundle = load_clip_or_fail(video, sidecar_path, **options)
        except click.ClickException as exc:
            raise CannotRead(exc.message) from None
        check_views(recorded, bundle)
        for run, config in configs:
            try:
                check_spf(config, bundle)
            except click.BadParameter as exc:
                raise CannotRead(f"{run.label}: {exc.message}") from None
        for warning in _version_warnings(recorded):
            click.echo(f"warning: {warning}", err=True)
        for run, _ in configs:
            added = knobs_added_since(run.tracker)
            if added:
                where = f"{run.label}: " if len(configs) > 1 else ""
                shown = ", ".join(f"{name}={value}" for name, value in added.items())
                click.echo(
                    f"note: {where}recorded before {len(added)} knob(s) existed; replayed as the "
                    f"tracker ran then: {shown}",
                    err=True,
                )
        shown = video if video is not None else sidecar_path
        click.echo(f"replaying {shown} ({len(configs)} run(s)) from {recording}", err=True)
        # Learnt here, where a signal stops at once (the frames defer it to their boundary);
        # the runs of a --compare recording differ only in their algorithm and share it.
        learnt = {}
        for _, config in configs:
            key = config.replace(algorithm="jcmm")
            if key not in learnt:
                learnt[key] = timed_backgrounds(bundle, config)[0]
    differ = False
    for run, config in configs:
        try:
            frames, expected = recorded.estimates(run.root)
        except RecordingReadError as exc:
            raise CannotRead(str(exc)) from None
        prefix = f"{run.root}/: " if run.root else ""
        try:
            difference = compare_run(
                bundle,
                config,
                frames,
                expected,
                stop=stop,
                backgrounds=learnt[config.replace(algorithm="jcmm")],
            )
        except StoppedReplay as stopped:
            click.echo(f"interrupted: {prefix}{stopped.so_far}", err=True)
            sys.exit(exit_code_of(stopped))
        if difference is None:
            click.echo(f"{prefix}identical")
            click.echo(
                f"  {prefix}frames {frames[0]}-{frames[-1]}: every joint's estimate bit for bit",
                err=True,
            )
        else:
            differ = True
            click.echo(f"{prefix}differs at {difference.describe()}")
    if differ:
        sys.exit(1)
    if len(configs) > 1:
        click.echo("identical")
