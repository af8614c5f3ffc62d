"""Options shared by the commands that track (``track``, the default ``record``, ``bench``).

The tracker's options are built from the knob declarations of :mod:`jcmm_viz.config` (type,
range, unit, help): one per knob, none written here. Each validates in its callback and
raises ``click.BadParameter``; ``tracker_options`` adds them all, and ``config_from_options``
turns the parsed values into a TrackerConfig.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import signal
import sys
import threading
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import click

from jcmm_viz.cli import exits
from jcmm_viz.cli.outputs import CommandError, output_file_option
from jcmm_viz.config import KNOBS, PRESETS, ConfigError, Knob, TrackerConfig, preset
from jcmm_viz.errors import JcmmError

__all__ = [
    "ClipSource",
    "DeferredStop",
    "Interrupted",
    "exit_code_of",
    "listed",
    "tracker_options",
    "config_from_options",
    "load_clip_or_fail",
    "TRACKER_KEYS",
    "check_spf",
    "clip_notes",
    "check_memory",
    "check_sizes",
    "recheck_sizes",
    "check_start",
    "memory_needed",
    "knob_option",
    "report_errors",
    "INTEGER",
    "FLOAT",
]


def whole_number(text: str) -> int:
    """``int(text)`` without Python's grouped digits (``1_000``), which no option takes."""
    if "_" in text:
        raise ValueError(f"{text!r} has an underscore")
    return int(text)


class _NoGroupedDigits:
    """A click number type that refuses Python's grouped digits (``1_000``), as ``--frames``
    does, rather than read them as 1000; ``what`` is the number it expects."""

    what = "number"

    def convert(self, value, param, ctx):
        if isinstance(value, str) and "_" in value:
            self.fail(f"{value.strip()[:12]!r} is not a {self.what} (no underscores)", param, ctx)
        return super().convert(value, param, ctx)


class Integer(_NoGroupedDigits, click.types.IntParamType):
    """click's integer, but a value of more digits than any count or seed (or Python's
    int-from-text limit) is refused in a short line rather than echoed whole, and grouped
    digits are refused (:class:`_NoGroupedDigits`)."""

    what = "whole number"
    #: More digits than this is no count or seed (2^63 has 19).
    MAX_DIGITS = 30

    def convert(self, value, param, ctx):
        if isinstance(value, str):
            digits = len(value.strip().lstrip("+-"))
            if digits > self.MAX_DIGITS:
                self.fail(
                    f"{value.strip()[:12]}... ({digits} digits) is too large a number", param, ctx
                )
        return super().convert(value, param, ctx)


INTEGER = Integer()


class Float(_NoGroupedDigits, click.types.FloatParamType):
    """click's float, but ``1_600`` is refused (:class:`_NoGroupedDigits`)."""


FLOAT = Float()


def _frame_range(ctx, param, value):
    if value is None:
        return None
    from jcmm_viz.clip import split_frame_range  # here: cv2 and numpy load with the clip

    try:
        return split_frame_range(value)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


def _view_names(ctx, param, value):
    """``--views C1,C3`` -> ``("C1", "C3")``; which names exist is the clip's to say."""
    if value is None:
        return None
    names = [name.strip() for name in value.split(",")]
    if not any(names):
        raise click.BadParameter(f"{value!r} names no view; give view names like C1,C3")
    if not all(names):
        raise click.BadParameter(f"{value!r} has an empty view name; separate names with one comma")
    repeated = [name for i, name in enumerate(names) if name in names[:i]]
    if repeated:
        raise click.BadParameter(f"{value!r} names view {repeated[0]!r} twice")
    return tuple(names)


def _cal_file(ctx, param, value):
    """``--camera FILE.cal``: a HumanEva-I camera file (read with the video, for its size)."""
    if value is None:
        return None
    if value.suffix.lower() != ".cal":
        raise click.BadParameter(f"{value}: expected a .cal camera file (HumanEva-I's 22 numbers)")
    if not value.is_file():
        raise click.BadParameter(f"{value}: camera file not found")
    return value


def _json_file(ctx, param, value):
    """``--joint-map FILE.json``: read by the clip loader (which reports what is in it)."""
    if value is None:
        return None
    if not value.is_file():
        raise click.BadParameter(f"{value}: joint mapping file not found")
    return value


def _checked(declared: Knob):
    """A click callback that refuses what ``declared`` does not allow, in its words."""

    def callback(ctx, param, value):
        if value is None:
            return None
        if declared.kind == "switch":
            value = value == "on"
        elif declared.kind == "pair":
            try:
                value = tuple(whole_number(v) for v in value.lower().split("x"))
            except ValueError:
                raise click.BadParameter(f"{value!r} is not HUExSAT, e.g. 12x4") from None
        try:
            declared.check(value)
        except ConfigError:
            if isinstance(value, float) and not math.isfinite(value):  # inf is >= 0 too
                raise click.BadParameter(
                    f"must be a finite number {declared.phrase()}, got {value}"
                ) from None
            raise click.BadParameter(f"must be {declared.phrase()}") from None
        return value

    return callback


def knob_callback(name: str):
    """The click callback checking a value of the knob ``name`` as the tracker options do
    (for a command that declares such an option itself, e.g. ``bench --seed``)."""
    return _checked(KNOBS[name])


def _shown_default(value) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, tuple):
        return "x".join(map(str, value))
    return f"{value:g}" if isinstance(value, float) else str(value)


def knob_option(declared: Knob):
    """The click option of one declared knob: its type, range check, and help with the unit
    and each preset's value."""
    kinds = {
        "float": dict(type=FLOAT),
        "int": dict(type=INTEGER),
        "switch": dict(type=click.Choice(["on", "off"])),
        "choice": dict(type=click.Choice(list(declared.choices))),
        "pair": dict(metavar="HxS"),
    }
    unit = f" [{declared.unit}]" if declared.unit else ""
    presets = ", ".join(
        f"{name} {_shown_default(getattr(cfg, declared.name))}" for name, cfg in PRESETS.items()
    ).capitalize()
    names = [declared.flag] + (["-n"] if declared.name == "particles" else [])
    if declared.name == "preset":
        return click.option(
            *names, declared.name, default="robust", show_default=True,
            type=click.Choice(sorted(PRESETS)),
            help="paper: the paper as written; robust: what makes it track.",
        )  # fmt: skip
    return click.option(
        *names,
        declared.name,
        default=None,
        callback=_checked(declared),
        help=f"{declared.help.rstrip('.')}{unit}. {presets}.",
        **kinds[declared.kind],
    )


TRACKER_KEYS = tuple(KNOBS)


#: The parameters :func:`tracker_options` gathers into one :class:`ClipSource`.
_SOURCE_PARAMS = ("clip", "sidecar", "views", "camera", "keep_first_frames", "joint_map")


@dataclass(frozen=True)
class ClipSource:
    """Where a command's clip comes from: the CLIP argument and ``--sidecar``, ``--views``,
    ``--camera``, ``--keep-first-frames`` and ``--joint-map``, as given (None: not given)."""

    path: Path
    sidecar: Path | None = None
    views: tuple[str, ...] | None = None
    camera: Path | None = None
    keep_first_frames: bool = False
    joint_map: Path | None = None

    def loading_options(self) -> dict:
        """The keyword options of :func:`jcmm_viz.clip.load_clip` (a recording keeps them, so
        that ``replay`` loads the clip the same way)."""
        return dict(
            views=self.views,
            camera=self.camera,
            keep_first_frames=self.keep_first_frames,
            joint_map=self.joint_map,
        )

    def load(self, frame_range):
        """``(clip, start, stop)``: the clip loaded (:func:`load_clip_or_fail`), ``--frames``
        within it (:func:`frame_bounds`) and its start frame checked (:func:`check_start`);
        every failure one line, before anything is written."""
        clip = load_clip_or_fail(self.path, self.sidecar, **self.loading_options())
        start, stop = frame_bounds(frame_range, clip.frame_count, self.path)
        check_start(clip, start, self.path)
        return clip, start, stop


def tracker_options(func):
    """Add ``--sidecar``, ``--views``, ``--camera``, ``--keep-first-frames``, ``--joint-map``,
    ``--frames`` and one option per declared knob (config.KNOBS). The command is called with
    the CLIP argument and the first five gathered into ``source``, a :class:`ClipSource`."""
    decorators = [
        click.option(
            "--sidecar",
            type=click.Path(dir_okay=False, path_type=Path),
            help="The JSON sidecar (default: CLIP with .json; a HumanEva-I trial video without "
            "one is read in place).",
        ),
        click.option(
            "--views",
            callback=_view_names,
            metavar="NAME,...",
            help="Use these views of a multi-view clip, in this order (default: every view; "
            "HumanEva-I in place: cameras of the trial, e.g. C1,C2,C3).",
        ),
        click.option(
            "--camera",
            type=click.Path(dir_okay=False, path_type=Path),
            callback=_cal_file,
            metavar="FILE.cal",
            help="Replace the camera of a one-view clip with this HumanEva-I .cal file.",
        ),
        click.option(
            "--keep-first-frames",
            is_flag=True,
            help="HumanEva-I read in place: keep the first 5 video frames (skipped by default: "
            "the dataset's XVID bug).",
        ),
        click.option(
            "--joint-map",
            type=click.Path(dir_okay=False, path_type=Path),
            callback=_json_file,
            metavar="FILE.json",
            help="HumanEva-I read in place: the C3D points of the joints, as JSON {joint: label "
            "or [labels to average]} (default RCLO, RHUO, RRAO; docs/humaneva.md).",
        ),
        click.option(
            "--frames",
            "frame_range",
            callback=_frame_range,
            metavar="A:B",
            help="Track frames A..B-1 only.",
        ),
    ]
    decorators += [knob_option(declared) for declared in KNOBS.values()]

    @functools.wraps(func)
    def gathered(**kwargs):
        given = {name: kwargs.pop(name) for name in _SOURCE_PARAMS}
        return func(source=ClipSource(given.pop("clip"), **given), **kwargs)

    for decorator in reversed(decorators):
        gathered = decorator(gathered)
    return gathered


def config_from_options(options: dict) -> TrackerConfig:
    """The preset named by ``options['preset']`` with every given knob applied."""
    values = {k: options.get(k) for k in TRACKER_KEYS if k != "preset"}
    try:
        return preset(options.get("preset") or "robust", **values)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


def _as_known(config: TrackerConfig, clip) -> TrackerConfig:
    """``config`` as it applies to ``clip`` as far as is known: before the background pass a
    body the images have not yet judged (ground truth for frame 0 alone) counts as still, the
    smallest run, so that the checks refuse at once what no run could do; the commands check
    again after the pass (:func:`check_sizes`), which judges it."""
    from jcmm_viz.pipeline import clip_config

    return clip_config(config, clip, unseen=False)


def check_sizes(configs, clip, where: Path | str | None = None, command: str = "track") -> None:
    """:func:`check_spf` and :func:`check_memory` for each configuration of a run."""
    for config in configs:
        check_spf(config, clip)
        check_memory(config, clip, where, command=command)


def recheck_sizes(configs, clip, where: Path | str | None = None, command: str = "track") -> None:
    """:func:`check_sizes` again after the background pass, for the configurations whose
    clip the pass judged (the ground truth could not say whether the body moves): only
    their run can have grown since."""
    from jcmm_viz.pipeline import judged_by_images

    check_sizes([c for c in configs if judged_by_images(c, clip)], clip, where, command)


def check_spf(config: TrackerConfig, clip, where: Path | str | None = None) -> None:
    """SPF's combination limit (:func:`jcmm_viz.parts.check_combinations`) as a usage error
    on ``--particles`` (exit 2), the same in every command, before anything is written.
    Counted as ``config`` applies to ``clip``: a root that moves is tracked, one joint more
    in N^K (the check passed, and SPF stopped after JCMMPF's whole run of ``--compare``)."""
    if config.algorithm != "spf":
        return
    from jcmm_viz.errors import TrackingError
    from jcmm_viz.parts import check_combinations

    try:
        check_combinations(clip.skeleton, _as_known(config, clip))
    except TrackingError as exc:
        message = f"{where}: {exc}" if where is not None else str(exc)
        raise click.BadParameter(message, param_hint="--particles") from None


#: Where the docs say why one view cannot follow a root that moves in depth.
ONE_VIEW_DEPTH_DOCS = "docs/real-footage.md#what-still-fails-and-why"
#: Where a user reads what --root-motion does (the note when the ground truth cannot say).
ROOT_MOTION_DOCS = "docs/tracker.md#a-body-that-moves"


def clip_notes(config: TrackerConfig, clip) -> None:
    """A line on stderr for each thing the clip's data cannot tell the tracker (call it after
    the background pass, which looks at the images where the ground truth cannot say):

    * whether the body moves, when its ground truth is frame 0's alone and ``root_motion``
      is ``auto``: what the images show, and how to say otherwise (measured on the real
      footage with frame 0's ground truth only: the images show the body moving, and the run
      is the same bits as with the whole reference; held, the wrist was 225.6 mm off);
    * depth, when a clip of one view tracks its root: the root follows the body across the
      camera's ray only (the real footage, each view alone: the wrist 328-541 mm off,
      docs/real-footage.md)."""
    from jcmm_viz.pipeline import clip_config, judged_by_images, seen_moving, seen_reason

    applied = clip_config(config, clip)
    if config.track_moving_root and judged_by_images(config, clip):
        moving, share = seen_moving(clip, config)
        seen = seen_reason(moving, share)
        then = (
            "so its root is tracked (--root-motion still holds it)"
            if moving
            else "so its root is held (--root-motion moving tracks it)"
        )
        click.echo(
            f"note: the ground truth gives frame 0 only; {seen}, {then} ({ROOT_MOTION_DOCS})",
            err=True,
        )
    if len(clip.views) == 1 and applied.track_root:
        click.echo(
            "note: one view sees no depth: the tracked root follows the body across the "
            "camera's ray only, and a root that moves towards or away from the camera takes "
            f"the arm with it ({ONE_VIEW_DEPTH_DOCS})",
            err=True,
        )


#: Bytes the tracker allocates per particle and tracked joint (measured: ``track`` peaks at
#: about 500 B, the Rerun recording of the default command at about 1.2 KiB, with the
#: per-frame event arrays, projections and rectangles); a little above, for headroom.
BYTES_PER_PARTICLE = {"track": 640, "record": 1400}
#: Bytes per SPF combination (its log-likelihood, weight and index arrays, float64).
BYTES_PER_COMBINATION = 64


def memory_needed(config: TrackerConfig, skeleton, command: str = "track") -> int:
    """About how many bytes a run of ``config`` on ``skeleton`` needs: K tracked joints x N
    particles x :data:`BYTES_PER_PARTICLE`, plus SPF's N^K combinations."""
    from jcmm_viz.parts import tracked_joints

    k = len(tracked_joints(skeleton, config.track_root))
    n = config.particles
    total = k * n * BYTES_PER_PARTICLE[command]
    if config.algorithm == "spf":
        total += n**k * BYTES_PER_COMBINATION
    return total


def machine_memory() -> int | None:
    """The machine's physical memory in bytes (None where the system does not say)."""
    import os

    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(
    config: TrackerConfig, clip, where: Path | str | None = None, command: str = "track"
) -> None:
    """Refuse ``--particles`` that cannot fit in the machine's memory (exit 2), with the
    estimate, before anything is read or written: a run that would be killed by the kernel
    part-way (or swap for hours) is a usage error another N fixes. Estimated as ``config``
    applies to ``clip`` (a root that moves is tracked too)."""
    have = machine_memory()
    need = memory_needed(_as_known(config, clip), clip.skeleton, command)
    if have is None or need <= have:
        return
    k = "N^K combinations" if config.algorithm == "spf" else "K joints x N particles"
    message = (
        f"{config.particles} particles per joint ({config.algorithm}, {k}) needs about "
        f"{need / 2**30:.1f} GiB, the machine has {have / 2**30:.1f} GiB; use fewer particles"
    )
    if where is not None:
        message = f"{where}: {message}"
    raise click.BadParameter(message, param_hint="--particles")


def check_start(clip, start: int, where: Path | str) -> None:
    """The first tracked frame must have complete ground truth (the track starts from it):
    a usage error on ``--frames`` (exit 2) naming the frames that have, before anything is
    written."""
    import numpy as np

    pose = clip.ground_truth_at(start)
    if pose is not None and np.isfinite(pose).all():
        return
    complete = np.flatnonzero(np.isfinite(clip.ground_truth).all(axis=(1, 2)))
    shown = ", ".join(str(int(f)) for f in complete[:5]) + (", ..." if complete.size > 5 else "")
    raise click.BadParameter(
        f"{where}: frame {start} has no complete ground truth to start the track from; the "
        f"frames with every joint known are {shown} (start --frames at one of them)",
        param_hint="--frames",
    )


def load_clip_or_fail(
    clip_path: Path,
    sidecar: Path | None,
    *,
    views=None,
    camera: Path | None = None,
    keep_first_frames: bool = False,
    joint_map: Path | None = None,
):
    """:func:`jcmm_viz.clip.load_clip`, its error as one line (exit 1); the clip's notes
    (the views' lengths differ, the files a HumanEva-I trial was read from, ...) are printed
    once to stderr."""
    from jcmm_viz.clip import load_clip

    try:
        clip = load_clip(
            clip_path,
            sidecar,
            views=views,
            camera=camera,
            keep_first_frames=keep_first_frames,
            joint_map=joint_map,
        )
    except JcmmError as exc:
        raise CommandError(str(exc)) from None
    for note in clip.notes:
        click.echo(f"note: {note}", err=True)
    return clip


#: What a command's run catches to stop part-way keeping every frame tracked (the table,
#: --metrics, --trajectory and the recording are still written): a signal, a library error,
#: and anything else, which is a bug (:func:`stop_message` says so).
RUN_STOPS = (KeyboardInterrupt, Exception)
#: Set (to anything) to also print the traceback of an unexpected error.
TRACEBACK_ENV = "JCMM_VIZ_TRACEBACK"


def stop_message(exc: BaseException) -> str:
    """The message of an error that stopped a run (for :class:`CommandError`, which puts it
    on one line): the library's own, or for anything else (a bug) its type and message and
    where to report it."""
    if isinstance(exc, JcmmError):
        return str(exc)
    if os.environ.get(TRACEBACK_ENV):
        traceback.print_exception(exc, file=sys.stderr)
    text = " ".join(str(exc).split())
    return (
        f"internal error: {type(exc).__name__}{': ' + text if text else ''} (a bug: please "
        f"report it with the recording, docs/bug-reports.md; {TRACEBACK_ENV}=1 shows where)"
    )


def report_errors(func):
    """Turn the library's one-line errors into a ClickException (one line, exit 1), any other
    exception (a bug) into the line :func:`stop_message` makes, and a signal that stopped the
    command outside a run's frame loop into the line ``interrupted`` and its exit status
    (129, 130 or 143; not click's "Aborted!", exit 1)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except KeyboardInterrupt as exc:
            click.echo("interrupted", err=True)
            sys.exit(exit_code_of(exc))
        except JcmmError as exc:
            raise CommandError(str(exc)) from None
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            raise CommandError(f"{where}{exc.strerror or exc}") from None
        except (click.ClickException, click.exceptions.Exit, click.Abort):
            raise
        except Exception as exc:  # a bug outside a run's frame loop: one line too
            raise CommandError(stop_message(exc)) from None

    return wrapper


def frame_bounds(frame_range, frame_count: int, video: Path | str) -> tuple[int, int]:
    """``--frames`` within ``video``'s frames (all of them without it); a range past the end
    is a BadParameter naming the video."""
    from jcmm_viz.clip import bound_frame_range

    start, stop = frame_range or (0, None)
    try:
        return bound_frame_range(start, stop, frame_count)
    except ValueError as exc:
        raise click.BadParameter(f"{video}: {exc}", param_hint="--frames") from None


class Interrupted(KeyboardInterrupt):
    """A run stopped by SIGINT (Ctrl-C), SIGTERM or SIGHUP: a KeyboardInterrupt that knows
    its signal (``signum``), its name and the exit status it means (:attr:`exit_code`)."""

    def __init__(self, signum: int = signal.SIGINT) -> None:
        self.signum = int(signum)
        super().__init__(self.name)

    @property
    def name(self) -> str:
        return "Ctrl-C" if self.signum == signal.SIGINT else signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        return exits.interrupted(self.signum)


def exit_code_of(interruption: BaseException) -> int:
    """The exit status of a KeyboardInterrupt (an :class:`Interrupted` knows its signal)."""
    return getattr(interruption, "exit_code", exits.interrupted(signal.SIGINT))


class DeferredStop:
    """Defer SIGINT (Ctrl-C), SIGTERM and SIGHUP to the next frame boundary: an observer that
    raises :class:`Interrupted` there.

    A signal landing inside the tracker's compiled kernels (numba) would surface as a
    SystemError rather than a KeyboardInterrupt; landing inside a Rerun call it could cut a
    frame in half. So the handler only notes the request and this observer, first in the
    list, raises :class:`Interrupted` before the recorder sees the next frame
    (``pipeline.run`` catches KeyboardInterrupt). A second signal interrupts at once (with
    the first one's exit status), but not while the command writes what it tracked
    (:meth:`writing`): people press Ctrl-C twice, and a second press there would throw away
    every frame of the recording. There the signal is told to wait (one line on stderr) and
    only the next one interrupts at once. Before the first frame (:meth:`preparing`) and
    with ``at_once=True`` (commands without frame boundaries: ``bench``, ``synth``) the
    first signal interrupts at once.

    While the block runs the three signals are handled alike; leaving it restores the
    previous handlers. Outside the main thread it installs nothing.
    """

    def __init__(self, *, at_once: bool = False) -> None:
        self.at_once = at_once
        #: The first signal received, or None.
        self.signum: int | None = None
        #: What :meth:`writing` names while it writes (and no frame loop runs), else None.
        self._writing: str | None = None
        self._told = False
        self._preparing = False
        #: Whether a frame boundary was seen: before the first, nothing tracked is worth a wait.
        self._tracked = False
        self._previous: dict[int, object] = {}

    def _handle(self, signum, frame) -> None:
        if self.at_once or self._preparing:
            raise Interrupted(signum if self.signum is None else self.signum)
        waits = self._writing is not None and self._tracked
        if self.signum is not None and (not waits or self._told):
            raise Interrupted(self.signum)
        if self.signum is None:
            self.signum = signum
        if waits:
            self._told = True
            again = Interrupted(signum).name
            try:
                click.echo(
                    f"stopping: still writing {self._writing}, which keeps every frame "
                    f"tracked; {again} again stops at once and loses it",
                    err=True,
                )
            except (OSError, ValueError):  # a closed or full stderr: the wait still holds
                pass

    @contextlib.contextmanager
    def preparing(self, said: str) -> Iterator[None]:
        """Before the first frame (loading the clip, learning the backgrounds): nothing is
        tracked that a stop could keep, so a signal stops at once, not after a background
        pass that takes seconds on 1080p footage. The command then ends: ``said`` on stderr
        and the signal's exit status."""
        self._preparing = True
        try:
            if self.signum is not None:
                raise Interrupted(self.signum)
            yield
        except KeyboardInterrupt as exc:
            click.echo(said, err=True)
            sys.exit(exit_code_of(exc))
        finally:
            self._preparing = False

    def writing(self, what: str) -> contextlib.AbstractContextManager:
        """While the block writes ``what`` (the recording, ``--metrics``, ...), a second
        signal waits for it (a third does not), once a frame has been tracked (before, there
        is nothing to keep); inside it, :meth:`tracking` marks the frame loops, where a
        second signal stops at once as before. With ``what`` empty (nothing to write) it
        changes nothing."""
        return self._writing_as(what) if what else contextlib.nullcontext()

    def tracking(self) -> contextlib.AbstractContextManager:
        """A frame loop inside :meth:`writing`: a second signal stops it at once (``run``
        keeps the frames before it), as it would a frame that takes minutes."""
        return self._writing_as(None)

    @contextlib.contextmanager
    def _writing_as(self, what: str | None) -> Iterator[None]:
        outer = self._writing
        self._writing = what
        try:
            yield
        finally:
            self._writing = outer

    @property
    def tracked(self) -> bool:
        """Whether a frame boundary has been seen (a frame was tracked)."""
        return self._tracked

    def __call__(self, event, image) -> None:
        if self.signum is not None:
            raise Interrupted(self.signum)
        self._tracked = True

    def __enter__(self) -> DeferredStop:
        if threading.current_thread() is threading.main_thread():
            for signum in exits.STOP_SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc_info) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous = {}


def listed(*paths: Path | str | None) -> str:
    """The paths given (None left out) as words: ``a.rrd``, ``a.rrd and m.json``, ``a.rrd,
    m.json and t.csv``; for what :meth:`DeferredStop.writing` names."""
    names = [str(path) for path in paths if path is not None]
    if len(names) < 2:
        return "".join(names)
    return ", ".join(names[:-1]) + " and " + names[-1]


def _frame_memory(ctx, param, value):
    if value is None:
        return default_frame_memory()
    if value < 0:
        raise click.BadParameter(f"must be 0 or more MiB, not {value}")
    return value << 20


#: ``--frame-memory``'s default, shown in its help: ``pipeline.KEEP_BYTES`` in MiB (not
#: imported, so that ``--help`` does not load the tracker; a test holds the two equal).
DEFAULT_FRAME_MEMORY_MIB = 1024


def default_frame_memory() -> int:
    """``--frame-memory``'s default in bytes: :data:`DEFAULT_FRAME_MEMORY_MIB`, or a quarter
    of the machine's memory where that is less (the frames kept are the command's largest
    allocation on large multi-view footage)."""
    budget = DEFAULT_FRAME_MEMORY_MIB << 20
    have = machine_memory()
    return budget if have is None else min(budget, have // 4)


def frame_memory_option(func):
    """Add ``--frame-memory MIB`` (``track`` and ``record``): how much memory the frames
    kept from the background pass may take, in bytes for the command
    (:func:`default_frame_memory` when not given)."""
    return click.option(
        "--frame-memory",
        type=INTEGER,
        callback=_frame_memory,
        metavar="MIB",
        help="Memory for the frames the background pass keeps for the tracker, so that each "
        f"view is decoded once (default {DEFAULT_FRAME_MEMORY_MIB} MiB, or a quarter of the "
        "machine's memory where that is less; past it, frames are decoded again; 0: keep "
        "none, the least memory). The results are the same either way.",
    )(func)


#: ``--metrics FILE.json`` (``track`` and ``record``), passed on as ``metrics_path``.
metrics_option = output_file_option(
    "--metrics",
    "metrics_path",
    metavar="FILE.json",
    help="Write the metrics as JSON here (a character device or a FIFO is written through; "
    "with record --compare one document per algorithm, under jcmm and spf).",
)


def per_frame_options(func):
    """Add ``--trajectory FILE.csv`` and ``--fail-on-lost`` (``track`` and ``record``)."""
    decorators = [
        output_file_option(
            "--trajectory",
            metavar="FILE.csv",
            help="Write one CSV row per frame and joint: the estimate (mm, px), the error where "
            "there is ground truth, the ESS, and whether the joint was lost (and why).",
        ),
        click.option(
            "--fail-on-lost",
            is_flag=True,
            help=f"Exit with status {exits.TRACKING_LOST} (after writing everything) if the lost-frame "
            "detector marked any joint lost at any frame.",
        ),
    ]
    for decorator in reversed(decorators):
        func = decorator(func)
    return func


def open_trajectory(path: Path | None, detector):
    """The ``--trajectory`` writer (None without the option), made before anything is
    tracked so that an unwritable path fails at once. Close it when the run is over; should
    the command end by an unexpected exception first, it is closed then (or its temporary
    file removed, when no frame was written)."""
    if path is None:
        return None
    from jcmm_viz.trajectory import TrajectoryWriter

    writer = TrajectoryWriter(path, detector)
    ctx = click.get_current_context(silent=True)
    if ctx is not None:
        ctx.call_on_close(writer.settle)
    return writer
