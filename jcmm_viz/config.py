"""Tracker configuration: every knob declared once, and the two presets (``paper``, ``robust``).

Each :class:`TrackerConfig` field is declared with :func:`knob`: its default, unit, valid range
and one-line help. The declaration is the single source of the field's validation
(:meth:`TrackerConfig.__post_init__`), its CLI option (``jcmm_viz.cli.options`` builds them
from :data:`KNOBS`) and the knob table of docs/tracker.md (:func:`knob_table`, checked by a
test). Which *parts* a configuration composes is decided in one place,
:func:`jcmm_viz.parts.compose`; no step of a filter reads a knob.

Each field where ``robust`` departs from the paper is one switch (:data:`ROBUST_SWITCHES`);
docs/tracker.md gives the reason and the measured effect of each (the ablation table).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import re
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Literal

__all__ = [
    "TrackerConfig",
    "Knob",
    "KNOBS",
    "PRESETS",
    "preset",
    "ROBUST_SWITCHES",
    "knob_table",
    "ConfigError",
    "SameAs",
    "completed",
    "parse_overrides",
]


class ConfigError(ValueError):
    """A knob's value is outside its declared range (the message names the knob)."""


@dataclass(frozen=True)
class SameAs:
    """A knob's ``before`` value that is another field's: the knob split that field in two
    (``multi_view_arm_height`` was ``arm_height`` for every clip)."""

    field: str


#: A knob without a ``before``: a configuration stored without it cannot be rebuilt.
_NO_BEFORE = object()


_RANGE = re.compile(r"^([\[(])\s*([^,\s]+)\s*,\s*([^,\s]+)\s*([\])])$")


def _bound(token: str) -> float:
    """``"inf"``, ``"-inf"``, ``"0.5"`` or a power ``"2^63"`` (exact as a float)."""
    if "^" in token:
        base, power = token.split("^")
        return float(int(base) ** int(power))
    return float(token)


@dataclass(frozen=True)
class Knob:
    """One tuning knob's declaration.

    Attributes:
        name: the TrackerConfig field.
        help: one line, for ``--help`` and the docs.
        unit: e.g. ``mm^2``, ``px``, ``mm/frame``; empty for a count or a choice.
        valid: an interval ``"[0, inf)"``, ``"(0, 1]"``, ... for numbers (always finite);
            empty for choices and switches.
        choices: the allowed values of a choice knob (from its ``Literal`` type).
        kind: ``float``, ``int``, ``switch`` (on/off), ``choice`` or ``pair`` (``HxS``).
        flag: the CLI option, ``--name-with-dashes`` unless given.
        tuning: False for the run's identity (algorithm, N, seed, preset) rather than tuning.
        before: for a knob added since recordings first stored their configuration, what
            the tracker did before it existed (a value, or :class:`SameAs` another field);
            :func:`completed` fills it into a configuration stored without the knob.
    """

    name: str
    help: str
    unit: str
    valid: str
    choices: tuple[str, ...]
    kind: str
    flag: str
    tuning: bool
    before: Any = _NO_BEFORE

    def bounds(self) -> tuple[float, float, bool, bool]:
        """``(low, high, low_closed, high_closed)`` of :attr:`valid`."""
        match = _RANGE.match(self.valid)
        if match is None:
            raise ValueError(f"knob {self.name}: bad range {self.valid!r}")
        lo_bracket, lo, hi, hi_bracket = match.groups()
        return _bound(lo), _bound(hi), lo_bracket == "[", hi_bracket == "]"

    def phrase(self) -> str:
        """The valid range in words: ``at least 1``, ``>= 0``, ``between 0 and 1``, ..."""
        if not self.valid:
            return " or ".join(self.choices) if self.choices else "on or off"
        lo, hi, lo_closed, hi_closed = self.bounds()
        low = f"{lo:g}"
        if math.isinf(hi):
            if lo_closed:
                return f"at least {low}" if self.kind in ("int", "pair") else f">= {low}"
            return f"> {low}"
        if lo_closed and hi_closed:
            return f"between {low} and {hi:g}"
        return f"in {self.valid}"

    def check(self, value: Any) -> None:
        """Raise :class:`ConfigError` naming the knob when ``value`` is not valid."""
        if self.kind == "switch":
            if not isinstance(value, bool):
                raise ConfigError(f"{self.name} must be on or off (a bool), not {value!r}")
            return
        if self.kind == "choice":
            if value not in self.choices:
                raise ConfigError(f"{self.name} must be {' or '.join(self.choices)}")
            return
        values = tuple(value) if self.kind == "pair" else (value,)
        if self.kind == "pair" and len(values) != 2:
            raise ConfigError(f"{self.name} must be a pair of integers")
        for v in values:
            self._check_number(v)

    def _check_number(self, value: Any) -> None:
        integral = self.kind in ("int", "pair")
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ConfigError(f"{self.name} must be a number, not {value!r}")
        if integral and not isinstance(value, numbers.Integral):
            raise ConfigError(f"{self.name} must be a whole number, not {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{self.name} must be finite, not {value!r}")
        lo, hi, lo_closed, hi_closed = self.bounds()
        above = value >= lo if lo_closed else value > lo
        below = value <= hi if hi_closed else value < hi
        if not (above and below):
            raise ConfigError(f"{self.name} must be {self.phrase()}, not {value!r}")


def knob(
    default: Any,
    help: str,
    *,
    unit: str = "",
    valid: str = "",
    flag: str | None = None,
    tuning: bool = True,
    before: Any = _NO_BEFORE,
) -> Any:
    """A TrackerConfig field with its knob declaration (the kind comes from the type)."""
    meta = dict(help=help, unit=unit, valid=valid, flag=flag, tuning=tuning, before=before)
    return field(default=default, metadata={"knob": meta})


@dataclass(frozen=True)
class TrackerConfig:
    """All the tracker's options, one :func:`knob` each. Units: mm, mm^2, px, frames.

    The longer story of each knob (why robust departs, what the ablation measured) is in
    docs/tracker.md; the help strings below are what ``--help`` prints.

    Notes on a few knobs:
        score: ``bhattacharyya`` is the paper's ``L = exp(-lambda (1 - BC))`` against the
            normalised frame-0 histogram; ``log_odds`` is ``log L = lambda * sum_pixels k *
            log(p_limb / p_image) / height``: each pixel's colour counts for or against the
            limb, so the score grows with the length of limb covered and falls past the joint.
        depth_branch: particles are split by which intersection of their viewing ray with the
            bone sphere they are (near or far: the image cannot tell them apart); the heavier
            side is kept (the previous estimate's side on a near tie) and the lighter one
            mirrored onto it along its rays, so the mean does not fall between the branches.
        root_step_bound: a tracked root has no sphere to hold it; its estimate may move at
            most this far from the previous one per frame and must stay in front of the
            camera (a frame where that acts is marked ``bounded`` in the event).
    """

    algorithm: Literal["jcmm", "spf"] = knob(
        "jcmm", "jcmm: the joint chain (K*N); spf: all N^K combinations.", tuning=False
    )
    particles: int = knob(
        100, "N, the particles per tracked joint.", valid="[1, inf)", flag="--particles",
        tuning=False,
    )  # fmt: skip
    seed: int = knob(0, "Seed of all randomness.", valid="[0, 2^63)", tuning=False)
    preset: Literal["paper", "robust"] = knob(
        "robust", "The preset this configuration came from.", tuning=False
    )
    track_root: bool = knob(False, "Track the root too (Eqn 3) instead of holding it (Eqn 13).")
    track_moving_root: bool = knob(
        True,
        "Track the root when the body moves (a lunge; root_motion says how that is known).",
        before=False,
    )
    root_motion: Literal["auto", "moving", "still"] = knob(
        "auto", "Whether the body carrying the root moves: auto, as the clip's ground truth "
        "says (more than 50 mm from frame 0), or where it has frame 0 alone, as the images "
        "show (frame 0's shoulder region against the clip's background); moving or still, "
        "whatever they say.", before="auto",
    )  # fmt: skip
    sigma: float = knob(
        1600.0, "Diagonal of Sigma in Eqn 9, read as a variance.", unit="mm^2", valid="[0, inf)"
    )
    root_sigma: float = knob(
        40.0, "Sigma of a tracked root; a torso barely moves.", unit="mm^2", valid="[0, inf)"
    )
    moving_root_sigma: float = knob(
        400.0, "Sigma of a root tracked because it moves (a lunge).", unit="mm^2",
        valid="[0, inf)", before=400.0,
    )  # fmt: skip
    root_flow: bool = knob(
        True, "A tracked root steps as the body's pixels around it move in the views (KLT).",
        before=False,
    )  # fmt: skip
    root_follow_flow: bool = knob(
        False, "A tracked root whose image motion was measured steps by exactly that; its "
        "likelihood then only shapes its cloud.", before=False,
    )  # fmt: skip
    moving_root_follow_flow: bool = knob(
        True, "The same for a root tracked because it moves (a lunge).", before=False
    )
    root_flow_sigma: float = knob(
        64.0, "Sigma of that root around the step its image motion gives.", unit="mm^2",
        valid="[0, inf)", before=64.0,
    )  # fmt: skip
    root_flow_radius: float = knob(
        150.0, "Radius of the region around the root whose image motion it follows.",
        unit="mm", valid="(0, inf)", before=150.0,
    )  # fmt: skip
    root_flow_moving_px: float = knob(
        2.0, "Where a view's foreground leaves that region no tracks, its motion from the "
        "region's tracks that moved at least this far (0: none).", unit="px",
        valid="[0, inf)", before=0.0,
    )  # fmt: skip
    root_context: float = knob(
        0.0, "With several views, weight of the rectangle above a tracked root (its frame-0 look).",
        valid="[0, inf)", before=0.0,
    )  # fmt: skip
    root_max_step: float = knob(
        0.0, "A tracked root's estimate steps at most this far per frame (0: any).", unit="mm",
        valid="[0, inf)", before=0.0,
    )  # fmt: skip
    moving_root_max_step: float = knob(
        0.0, "The same for a root tracked because it moves (a lunge), per frame whatever "
        "the frame rate; with the speed bound too, the shorter stride wins (0: none).",
        unit="mm", valid="[0, inf)", before=0.0,
    )  # fmt: skip
    moving_root_max_speed: float = knob(
        1800.0, "A root tracked because it moves steps at most this fast: its stride per frame "
        "is this over the clip's frame rate (1800 is 30 mm a frame at 60 fps, 72 at 25; 0: "
        "any).", unit="mm/s", valid="[0, inf)", before=0.0,
    )  # fmt: skip
    root_step_bound: float = knob(
        150.0, "Most a tracked root's estimate moves per frame.", unit="mm", valid="(0, inf)"
    )
    arm_height: float = knob(
        20.0, "ArmHeight, the rectangle's height.", unit="px", valid="(0, inf)"
    )
    multi_view_arm_height: float = knob(
        20.0,
        "ArmHeight when several views are tracked.",
        unit="px",
        valid="(0, inf)",
        before=SameAs("arm_height"),
    )
    max_image_side: int = knob(
        1024, "Score frames at the first halving whose longer side is at most this; 0: full size.",
        unit="px", valid="[0, inf)", before=0,
    )  # fmt: skip
    foreground: bool = knob(
        True,
        "Give background pixels a bin of their own (a given background, or the median frame "
        "of a clip whose root moves).",
        before=False,
    )
    foreground_threshold: float = knob(
        25.0, "A pixel is foreground when a channel differs from the background by more.",
        valid="(0, 255]", before=25.0,
    )  # fmt: skip
    background_frames: int = knob(
        25,
        "Frames, spread over the clip, whose median is the background.",
        valid="[1, 10000]",
        before=25,
    )
    background_share: float = knob(
        0.3,
        "A learnt background is known where at least this share of those frames agree with it.",
        valid="(0, 1]",
        before=0.75,
    )
    edge_weight: float = knob(
        0.0, "Weight of the edges along a limb's two borders (px of limb with an edge).",
        valid="[0, inf)", before=0.0,
    )  # fmt: skip
    edge_threshold: float = knob(
        60.0,
        "Sobel gradient an edge pixel has at least (grey levels).",
        valid="(0, inf)",
        before=60.0,
    )
    multi_view_trim: int = knob(
        1,
        "With four views or more, each particle's this many worst-scoring views abstain "
        "(three always count).",
        valid="[0, 16]",
        before=0,
    )
    multi_view_row_step: int = knob(
        3, "With several views, score every n-th image row of a rectangle 15 px or higher.",
        valid="[1, 16]", before=1
    )  # fmt: skip
    row_step: int = knob(
        3, "With one view, score every n-th image row of a rectangle 15 px or higher.",
        valid="[1, 16]", before=1
    )  # fmt: skip
    colour_space: Literal["rgb", "hsv"] = knob(
        "hsv", "Histogram colours: rgb bins, or hue-saturation plus brightness bins."
    )
    rgb_bins: int = knob(8, "Bins per channel with rgb.", valid="[1, 64]")
    hs_bins: tuple[int, int] = knob((12, 4), "Hue x saturation bins with hsv.", valid="[1, 64]")
    v_bins: int = knob(4, "Brightness bins for grey or dark pixels with hsv.", valid="[0, 64]")
    score: Literal["bhattacharyya", "log_odds"] = knob(
        "log_odds", "How a rectangle is compared with frame 0."
    )
    likelihood_lambda: float = knob(0.03, "Lambda of the score.", valid="(0, inf)")
    end_cap: bool = knob(False, "Also score a cap beyond the joint (sees the limb's length).")
    end_cap_length: float = knob(8.0, "Length of the end cap.", unit="px", valid="(0, inf)")
    end_cap_weight: float = knob(20.0, "Lambda of the end cap.", valid="[0, inf)")
    speed_model: Literal["lsq", "ridge"] = knob(
        "ridge", "Eqn 12 fit: plain least squares, or ridge-stabilised and capped."
    )
    speed_window: int = knob(10, "Past frames the Eqn 12 fit uses.", valid="[2, 10000]")
    ridge: float = knob(
        5.0,
        "Ridge strength, in pseudo-samples (ridge only; 0: plain least squares, capped).",
        valid="[0, inf)",
    )
    max_speed: float = knob(
        60.0, "Cap on the ridge model's speed.", unit="mm/frame", valid="(0, inf)"
    )
    depth_branch: bool = knob(True, "Keep the Eqn 7 estimate on one depth branch.")
    estimate_on_sphere: bool = knob(True, "Put the Eqn 7 mean back onto the sphere.")
    child_lookahead: float = knob(
        0.0, "Weight of the children's predicted limbs in a joint's score.", valid="[0, inf)"
    )
    multi_view_lookahead: float = knob(
        2.0,
        "The same weight when several views are tracked.",
        valid="[0, inf)",
        before=SameAs("child_lookahead"),
    )
    refine_layers: int = knob(
        0, "Annealing-style refinement layers per joint and frame.", valid="[0, 100]"
    )
    refine_shrink: float = knob(0.5, "Jitter shrink per refinement layer.", valid="(0, 1]")
    resample_threshold: float = knob(0.5, "Resample when ESS < this * N.", valid="[0, 1]")
    max_combinations: int = knob(
        2_000_000, "SPF refuses more N^K combinations than this.", valid="[1, inf)"
    )

    def __post_init__(self) -> None:
        for declared in KNOBS.values():
            declared.check(getattr(self, declared.name))

    def for_clip(self, root_moves: bool, *, fps: float | None = None) -> TrackerConfig:
        """This configuration as it applies to a clip whose ground-truth root
        ``root_moves``: with ``track_moving_root``, a moving root is tracked
        (``track_root`` on) with ``moving_root_sigma`` as its sigma, the smaller of
        ``moving_root_max_step`` and ``moving_root_max_speed / fps`` (each where set) as its
        longest step per frame (``root_max_step``), and ``moving_root_follow_flow`` as its
        ``root_follow_flow``. ``fps``: the clip's frame rate (None: unknown, so no speed
        bound). Applying it twice changes nothing more.

        The stride is a speed because a torso's is: 30 mm a frame, measured on the real
        footage at 60 fps, is 0.75 m/s at 25 fps, where the CMU punch's shoulder moves 1.27
        m/s; held to 30 mm there the rendered punch (its own body motion, three views) lost
        the wrist on 60 of 149 frames, at 72 mm (1.8 m/s) on 11 (docs/benchmarks.md, "A
        body that moves").

        Several views alone do not track a root that stays put: measured on the rendered
        3-view clips, tracking their still shoulder took the mean wrist error from 14.5 to
        17.4 mm (docs/benchmarks.md). A still root tracked on purpose does not follow its
        image motion by default: where its children's look-ahead is good evidence it holds
        the root better than the image motion, which drifts (the rendered CMU punch with 2
        views: shoulder 29.1 mm against 74.8 when following, docs/benchmarks.md); where the
        body moves, as on the real footage, the look-ahead pulls the root into the chest and
        following is better (shoulder 106.5 -> 66.3 mm, docs/real-footage.md)."""
        if not (self.track_moving_root and root_moves):
            return self
        return self.replace(
            track_root=True,
            root_sigma=self.moving_root_sigma,
            root_max_step=self.moving_stride(fps),
            root_follow_flow=self.moving_root_follow_flow,
        )

    def moving_stride(self, fps: float | None) -> float:
        """The longest step per frame of a root tracked because it moves, at ``fps`` frames a
        second: the smaller of ``moving_root_max_step`` and ``moving_root_max_speed / fps``,
        each where set (0: no stride)."""
        strides = [self.moving_root_max_step] if self.moving_root_max_step > 0 else []
        if self.moving_root_max_speed > 0 and fps is not None and fps > 0:
            strides.append(self.moving_root_max_speed / fps)
        return min(strides, default=0.0)

    def changes_for_clip(self, root_moves: bool, *, fps: float | None = None) -> dict[str, Any]:
        """The fields :meth:`for_clip` changes, each with the value it gives it (empty when
        it changes none): what a run on such a clip tracks with beyond what was asked."""
        asked, applied = self.as_dict(), self.for_clip(root_moves, fps=fps).as_dict()
        return {name: value for name, value in applied.items() if asked[name] != value}

    def arm_height_for(self, views: int) -> float:
        """ArmHeight for a clip of ``views`` views: ``arm_height`` for one, else
        ``multi_view_arm_height``. Robust has 20 px for both: measured, twice the paper's 10
        helps once depth is seen (the 3-view CMU punch wrist 22.0 -> 18.8 mm) and with one view
        too (nine rendered clips at N=200: wrist 53.0 / 52.0 -> 46.5 / 46.3 mm, frames lost
        147 / 158 -> 75 / 64 over two seeds), docs/tracker.md."""
        return self.arm_height if views == 1 else self.multi_view_arm_height

    def replace(self, **changes: Any) -> TrackerConfig:
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["hs_bins"] = list(self.hs_bins)
        return out


def _declare(f: dataclasses.Field) -> Knob:
    meta = dict(f.metadata["knob"])
    hint = typing.get_type_hints(TrackerConfig)[f.name]
    choices: tuple[str, ...] = ()
    if typing.get_origin(hint) is Literal:
        kind, choices = "choice", typing.get_args(hint)
    elif hint is bool:
        kind = "switch"
    elif hint is int:
        kind = "int"
    elif hint is float:
        kind = "float"
    else:
        assert hint == tuple[int, int], f"no knob kind for {f.name}: {hint}"
        kind = "pair"
    flag = meta.pop("flag") or "--" + f.name.replace("_", "-")
    return Knob(name=f.name, kind=kind, choices=choices, flag=flag, **meta)


#: Every field's declaration, in field order.
KNOBS: dict[str, Knob] = {f.name: _declare(f) for f in dataclasses.fields(TrackerConfig)}

_PAPER = TrackerConfig(
    preset="paper",
    sigma=40.0,
    colour_space="rgb",
    score="bhattacharyya",
    likelihood_lambda=20.0,
    end_cap=False,
    speed_model="lsq",
    depth_branch=False,
    estimate_on_sphere=False,
    refine_layers=0,
    multi_view_lookahead=0.0,
    arm_height=10.0,
    multi_view_arm_height=10.0,
    track_moving_root=False,
    root_flow=False,
    moving_root_follow_flow=False,
    max_image_side=0,
    multi_view_row_step=1,
    row_step=1,
    multi_view_trim=0,
    foreground=False,
    root_context=0.0,
)
_ROBUST = TrackerConfig(preset="robust")

PRESETS: dict[str, TrackerConfig] = {"paper": _PAPER, "robust": _ROBUST}

#: The fields where ``robust`` departs from ``paper``: the ablation switches.
ROBUST_SWITCHES: tuple[str, ...] = tuple(
    f.name
    for f in dataclasses.fields(TrackerConfig)
    if f.name != "preset" and getattr(_PAPER, f.name) != getattr(_ROBUST, f.name)
)


def completed(stored: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """A configuration as stored (``TrackerConfig.as_dict()`` field by field, e.g. by a
    recording) with each missing knob that declares a ``before`` filled with it: ``(the
    completed fields, the filled ones)``. Knobs missing without a ``before`` stay missing;
    a ``SameAs`` field missing too stays missing."""
    out = dict(stored)
    filled = {}
    for name, declared in KNOBS.items():
        if name in out or declared.before is _NO_BEFORE:
            continue
        before = declared.before
        if isinstance(before, SameAs):
            if before.field not in stored:
                continue
            before = stored[before.field]
        out[name] = filled[name] = before
    return out, filled


_KIND_WORDS = {
    "switch": "an on/off",
    "pair": "a pair (HxS)",
    "int": "a whole-number",
    "float": "a number",
    "choice": "a choice",
}
_SWITCH_WORDS = {"on": True, "off": False, "1": True, "0": False, "true": True, "false": False}


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """``FIELD=VALUE`` texts (a benchmark's ``--set``) as TrackerConfig overrides, each typed
    as its knob declares: a switch ``on``/``off`` (``1``/``0``, ``true``/``false``), a pair
    ``12,4`` or ``12x4``, a choice as written, an int or a float. Ranges are checked when a
    configuration is built. Raises ConfigError naming the item that is not one."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        declared = KNOBS.get(name.strip())
        if not sep or declared is None or declared.name == "preset":
            raise ConfigError(f"{item!r}: expected FIELD=VALUE with a TrackerConfig field")
        text = text.strip()
        try:
            if declared.kind == "switch":
                value: Any = _SWITCH_WORDS[text.lower()]
            elif declared.kind == "pair":
                value = tuple(int(v) for v in text.replace("x", ",").split(","))
            elif declared.kind == "int":
                value = int(text)
            elif declared.kind == "float":
                value = float(text)
            else:
                value = text
        except (KeyError, ValueError):
            raise ConfigError(
                f"{item!r}: {declared.name} is {_KIND_WORDS[declared.kind]} knob"
            ) from None
        out[declared.name] = value
    return out


def preset(name: str, **overrides: Any) -> TrackerConfig:
    """The named preset with ``overrides`` applied (None values are ignored)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {', '.join(PRESETS)}")
    changes = {k: v for k, v in overrides.items() if v is not None}
    return PRESETS[name].replace(**changes)


def _shown(value: Any) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, tuple):
        return "x".join(str(v) for v in value)
    if isinstance(value, float) and value.is_integer():
        return f"{value:.0f}"
    if isinstance(value, int) and value >= 10_000:
        return f"{value:_}".replace("_", " ")
    return str(value)


def knob_table() -> str:
    """The markdown table of every knob (docs/tracker.md carries it; a test compares):
    its value in each preset (bold where robust departs), flag, unit, range and help."""
    lines = [
        "| field | `paper` | `robust` | CLI flag | unit | valid | meaning |",
        "|---|---|---|---|---|---|---|",
    ]
    for k in KNOBS.values():
        if k.name == "preset":
            continue
        values = [_shown(getattr(PRESETS[p], k.name)) for p in ("paper", "robust")]
        name = f"`{k.name}`"
        if k.name in ROBUST_SWITCHES:
            name, values = f"**{name}**", [f"**{v}**" for v in values]
        metavar = {"switch": " on|off", "choice": " " + "|".join(k.choices), "pair": " HxS"}
        flag = f"`{k.flag}{metavar.get(k.kind, '')}`".replace("|", "\\|")
        lines.append(
            f"| {name} | {values[0]} | {values[1]} | {flag} | {k.unit} | {k.valid} | {k.help} |"
        )
    return "\n".join(lines)
