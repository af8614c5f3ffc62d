"""Options shared by the commands that track (``track``, the default ``record``, ``bench``).

Each option validates in its callback and raises ``click.BadParameter``; ``tracker_options``
adds them all, and ``config_from_options`` turns the parsed values into a TrackerConfig.
"""

from __future__ import annotations

import functools
import signal
import threading
from pathlib import Path

import click

from jcmm_viz.config import PRESETS, TrackerConfig, preset
from jcmm_viz.errors import JcmmError

__all__ = [
    "DeferredCtrlC",
    "tracker_options",
    "config_from_options",
    "load_clip_or_fail",
    "TRACKER_KEYS",
    "report_errors",
]


def _positive_int(ctx, param, value):
    if value is not None and value < 1:
        raise click.BadParameter("must be at least 1")
    return value


def _non_negative(ctx, param, value):
    if value is not None and not value >= 0:
        raise click.BadParameter("must be >= 0")
    return value


def _positive(ctx, param, value):
    if value is not None and not value > 0:
        raise click.BadParameter("must be > 0")
    return value


def _fraction(ctx, param, value):
    if value is not None and not 0 <= value <= 1:
        raise click.BadParameter("must be between 0 and 1")
    return value


def _frame_range(ctx, param, value):
    if value is None:
        return None
    from jcmm_viz.clip import split_frame_range  # here: cv2 and numpy load with the clip

    try:
        return split_frame_range(value)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


_SWITCH = click.Choice(["on", "off"])


def _switch(ctx, param, value):
    return None if value is None else value == "on"


def _bin_pair(ctx, param, value):
    if value is None:
        return None
    try:
        hue, sat = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{value!r} is not HUExSAT, e.g. 12x4") from None
    if hue < 1 or sat < 1:
        raise click.BadParameter("both bin counts must be at least 1")
    return (hue, sat)


# (option name, config field, click kwargs): one per tuning knob.
_KNOBS = [
    (
        "--sigma",
        "sigma",
        dict(
            type=float,
            callback=_non_negative,
            help="Diagonal of Sigma in Eqn 9, a variance in mm^2 (paper 40).",
        ),
    ),
    (
        "--root-sigma",
        "root_sigma",
        dict(type=float, callback=_non_negative, help="Sigma of a tracked root, mm^2."),
    ),
    (
        "--arm-height",
        "arm_height",
        dict(type=float, callback=_positive, help="ArmHeight: rectangle height in px (paper 10)."),
    ),
    (
        "--colour-space",
        "colour_space",
        dict(type=click.Choice(["rgb", "hsv"]), help="Histogram colour space."),
    ),
    (
        "--likelihood-lambda",
        "likelihood_lambda",
        dict(
            type=float,
            callback=_positive,
            help="Lambda of the score (bhattacharyya: L = exp(-lambda (1 - BC))).",
        ),
    ),
    (
        "--end-cap",
        "end_cap",
        dict(
            type=_SWITCH,
            callback=_switch,
            help="Score a cap beyond the joint (sees the limb's length).",
        ),
    ),
    (
        "--end-cap-length",
        "end_cap_length",
        dict(type=float, callback=_positive, help="End cap length in px."),
    ),
    (
        "--end-cap-weight",
        "end_cap_weight",
        dict(type=float, callback=_non_negative, help="End cap lambda."),
    ),
    (
        "--speed-model",
        "speed_model",
        dict(
            type=click.Choice(["lsq", "ridge"]),
            help="Eqn 12 fit: plain least squares or ridge-stabilised.",
        ),
    ),
    (
        "--speed-window",
        "speed_window",
        dict(type=int, callback=_positive_int, help="Past frames the Eqn 12 fit uses."),
    ),
    (
        "--ridge",
        "ridge",
        dict(
            type=float, callback=_non_negative, help="Ridge strength of the stabilised speed model."
        ),
    ),
    (
        "--max-speed",
        "max_speed",
        dict(type=float, callback=_positive, help="Speed cap of the stabilised model, mm/frame."),
    ),
    (
        "--depth-branch",
        "depth_branch",
        dict(type=_SWITCH, callback=_switch, help="Keep the estimate on one depth branch."),
    ),
    (
        "--estimate-on-sphere",
        "estimate_on_sphere",
        dict(type=_SWITCH, callback=_switch, help="Put the Eqn 7 mean back on the sphere."),
    ),
    (
        "--score",
        "score",
        dict(
            type=click.Choice(["bhattacharyya", "log_odds"]),
            help="How a rectangle is compared with frame 0.",
        ),
    ),
    (
        "--child-lookahead",
        "child_lookahead",
        dict(
            type=float,
            callback=_non_negative,
            help="Weight of the children's limbs in a joint's score.",
        ),
    ),
    (
        "--refine-layers",
        "refine_layers",
        dict(type=int, callback=_non_negative, help="Annealing-style refinement layers per joint."),
    ),
    (
        "--resample-threshold",
        "resample_threshold",
        dict(type=float, callback=_fraction, help="Resample when ESS < this * N."),
    ),
    (
        "--rgb-bins",
        "rgb_bins",
        dict(type=int, callback=_positive_int, help="Bins per channel with --colour-space rgb."),
    ),
    (
        "--hs-bins",
        "hs_bins",
        dict(callback=_bin_pair, metavar="HxS", help="Hue x saturation bins with hsv, e.g. 12x4."),
    ),
    (
        "--v-bins",
        "v_bins",
        dict(type=int, callback=_non_negative, help="Brightness bins for grey pixels with hsv."),
    ),
    (
        "--refine-shrink",
        "refine_shrink",
        dict(type=float, callback=_positive, help="Jitter shrink per refinement layer (0, 1]."),
    ),
    (
        "--max-combinations",
        "max_combinations",
        dict(type=int, callback=_positive_int, help="SPF refuses more N^K combinations than this."),
    ),
    (
        "--track-root",
        "track_root",
        dict(
            type=_SWITCH,
            callback=_switch,
            help="Track the root too (Eqn 3) instead of holding it (Eqn 13).",
        ),
    ),
]

TRACKER_KEYS = ("preset", "particles", "algorithm", "seed") + tuple(field for _, field, _ in _KNOBS)


def tracker_options(func):
    """Add ``--sidecar --preset --particles --algorithm --seed --frames`` and every knob."""
    decorators = [
        click.option(
            "--sidecar",
            type=click.Path(dir_okay=False, path_type=Path),
            help="The JSON sidecar (default: CLIP with .json).",
        ),
        click.option(
            "--preset",
            type=click.Choice(sorted(PRESETS)),
            default="robust",
            show_default=True,
            help="paper: the paper as written; robust: tracks.",
        ),
        click.option(
            "--particles",
            "-n",
            type=int,
            callback=_positive_int,
            help="Particles per joint, N (default 100).",
        ),
        click.option(
            "--algorithm",
            type=click.Choice(["jcmm", "spf"]),
            help="jcmm (joint chain, K*N) or spf (N^K combinations).",
        ),
        click.option("--seed", type=int, help="Seed for all randomness (default 0)."),
        click.option(
            "--frames",
            "frame_range",
            callback=_frame_range,
            metavar="A:B",
            help="Track frames A..B-1 only.",
        ),
    ]
    decorators += [click.option(name, field, default=None, **kw) for name, field, kw in _KNOBS]
    for decorator in reversed(decorators):
        func = decorator(func)
    return func


def config_from_options(options: dict) -> TrackerConfig:
    """The preset named by ``options['preset']`` with every given knob applied."""
    values = {k: options.get(k) for k in TRACKER_KEYS if k != "preset"}
    try:
        return preset(options.get("preset") or "robust", **values)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


def load_clip_or_fail(clip_path: Path, sidecar: Path | None):
    from jcmm_viz.clip import load_clip

    try:
        return load_clip(clip_path, sidecar)
    except JcmmError as exc:
        raise click.ClickException(str(exc)) from None


def report_errors(func):
    """Turn the library's one-line errors into a ClickException (one line, exit 1)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except JcmmError as exc:
            raise click.ClickException(str(exc)) from None
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            raise click.ClickException(f"{where}{exc.strerror or exc}") from None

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


class DeferredCtrlC:
    """Defer Ctrl-C to the next frame boundary: an observer that raises KeyboardInterrupt there.

    A SIGINT landing inside the tracker's compiled kernels (numba) would surface as a
    SystemError rather than a KeyboardInterrupt; landing inside a Rerun call it could cut a
    frame in half. So the handler only notes the request and this observer, first in the
    list, raises KeyboardInterrupt before the recorder sees the next frame (``pipeline.run``
    catches it). A second Ctrl-C interrupts at once.
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous = None

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __call__(self, event, image) -> None:
        if self.requested:
            raise KeyboardInterrupt

    def __enter__(self) -> DeferredCtrlC:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc_info) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
