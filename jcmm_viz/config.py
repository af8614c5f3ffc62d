"""Tracker configuration: every tuning knob, and the two presets (``paper`` and ``robust``).

Each field where ``robust`` departs from the paper is one switch; docs/tracker.md gives the
reason and the measured effect of each (the ablation table).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

__all__ = ["TrackerConfig", "PRESETS", "preset", "ROBUST_SWITCHES"]

Algorithm = Literal["jcmm", "spf"]


@dataclass(frozen=True)
class TrackerConfig:
    """All the tracker's options. Units: mm, mm^2, pixels, frames.

    Attributes:
        algorithm: ``jcmm`` (joint-chain particle filter) or ``spf`` (the N^K baseline).
        particles: N, the particles per tracked joint.
        seed: drives all randomness.
        preset: the name of the preset the config came from (informational).
        track_root: False holds the root at its frame-0 position (the paper's Eqn 13 case);
            True tracks it with its own filter (Eqn 3) scored by a patch around its projection.
        sigma: the diagonal of Sigma in Eqn 9, read as a variance in mm^2 (paper: 40).
        root_sigma: the same for a tracked root (``track_root``); a torso barely moves.
        arm_height: ArmHeight, the rectangle's height in pixels (paper: 10).
        colour_space: ``rgb`` (bins on B, G, R) or ``hsv`` (hue-saturation bins plus
            brightness bins for the unsaturated pixels; steady under lighting change).
        rgb_bins: bins per channel in ``rgb``.
        hs_bins: (hue, saturation) bins in ``hsv``; ``v_bins`` for dark or grey pixels.
        score: how a rectangle's histogram is compared with frame 0: ``bhattacharyya``
            (the paper: ``L = exp(-lambda (1 - BC))`` against the normalised reference) or
            ``log_odds`` (``log L = lambda * sum_pixels k * log(p_limb / p_image) / height``:
            each pixel's colour counts for or against the limb, so the score grows with the
            length of limb covered and falls past the joint).
        likelihood_lambda: the lambda of either score.
        end_cap: score a cap beyond the joint too: it should not look like the limb but like
            what lay beyond the joint at frame 0 (sees the limb's length, fixes foreshortening).
        end_cap_length: the cap's length in pixels.
        end_cap_weight: the cap term's lambda.
        speed_model: ``lsq`` fits Eqn 12 by plain least squares as written; ``ridge`` shrinks
            the fit towards "the child moves with its parent" and caps the speed.
        speed_window: the past frames the Eqn 12 fit uses.
        ridge: the ridge strength of ``ridge`` (in units of samples).
        max_speed: the largest mu allowed by ``ridge``, mm per frame.
        depth_branch: keep one depth branch: False averages all particles (Eqn 7 as
            written); True splits them by which intersection of their viewing ray with the
            bone sphere they are (near or far side: the image cannot tell them apart), keeps
            the heavier side (the previous estimate's side on a near tie) and mirrors the
            lighter side's particles onto it along their rays, so the mean does not fall
            between the branches. The motion model carries the cloud through a crossing.
        estimate_on_sphere: put the Eqn 7 mean back onto the sphere (it falls inside).
        child_lookahead: weight of the children's evidence in a joint's score: each child's
            predicted position, put on its sphere around the particle, scored from it (0 in
            the paper: a joint sees only the limb that ends at it). Off in both presets: the
            ablation (docs/tracker.md) measured no gain for 17% more time.
        refine_layers: extra annealing-style layers per joint and frame: resample, jitter
            by ``sqrt(sigma) * refine_shrink^layer`` and score again (0 in the paper).
        refine_shrink: how much each layer shrinks the jitter.
        resample_threshold: resample when ESS < threshold * N.
        max_combinations: SPF refuses more combinations than this.
    """

    algorithm: Algorithm = "jcmm"
    particles: int = 100
    seed: int = 0
    preset: str = "robust"
    track_root: bool = False
    sigma: float = 1600.0
    root_sigma: float = 40.0
    arm_height: float = 10.0
    colour_space: Literal["rgb", "hsv"] = "hsv"
    rgb_bins: int = 8
    hs_bins: tuple[int, int] = (12, 4)
    v_bins: int = 4
    score: Literal["bhattacharyya", "log_odds"] = "log_odds"
    likelihood_lambda: float = 0.03
    end_cap: bool = False
    end_cap_length: float = 8.0
    end_cap_weight: float = 20.0
    speed_model: Literal["lsq", "ridge"] = "ridge"
    speed_window: int = 10
    ridge: float = 5.0
    max_speed: float = 60.0
    depth_branch: bool = True
    estimate_on_sphere: bool = True
    child_lookahead: float = 0.0
    refine_layers: int = 0
    refine_shrink: float = 0.5
    resample_threshold: float = 0.5
    max_combinations: int = 2_000_000

    def __post_init__(self) -> None:
        checks = [
            (self.algorithm in ("jcmm", "spf"), "algorithm must be jcmm or spf"),
            (self.particles >= 1, "particles must be at least 1"),
            (self.sigma >= 0 and self.root_sigma >= 0, "sigma must be >= 0"),
            (self.arm_height > 0, "arm_height must be > 0"),
            (self.colour_space in ("rgb", "hsv"), "colour_space must be rgb or hsv"),
            (
                self.score in ("bhattacharyya", "log_odds"),
                "score must be bhattacharyya or log_odds",
            ),
            (self.speed_model in ("lsq", "ridge"), "speed_model must be lsq or ridge"),
            (self.speed_window >= 2, "speed_window must be at least 2"),
            (0 <= self.resample_threshold <= 1, "resample_threshold must be in [0, 1]"),
            (self.likelihood_lambda > 0, "likelihood_lambda must be > 0"),
            (self.refine_layers >= 0, "refine_layers must be >= 0"),
            (0 < self.refine_shrink <= 1, "refine_shrink must be in (0, 1]"),
            (self.max_speed > 0 and self.ridge >= 0, "max_speed must be > 0, ridge >= 0"),
            (self.end_cap_length > 0 and self.end_cap_weight >= 0, "bad end cap"),
            (self.rgb_bins >= 1 and min(self.hs_bins) >= 1 and self.v_bins >= 0, "bad bins"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)

    def replace(self, **changes: Any) -> TrackerConfig:
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["hs_bins"] = list(self.hs_bins)
        return out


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
)
_ROBUST = TrackerConfig(preset="robust")

PRESETS: dict[str, TrackerConfig] = {"paper": _PAPER, "robust": _ROBUST}

#: The fields where ``robust`` departs from ``paper``: the ablation switches.
ROBUST_SWITCHES: tuple[str, ...] = tuple(
    f.name
    for f in dataclasses.fields(TrackerConfig)
    if f.name != "preset" and getattr(_PAPER, f.name) != getattr(_ROBUST, f.name)
)


def preset(name: str, **overrides: Any) -> TrackerConfig:
    """The named preset with ``overrides`` applied (None values are ignored)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {', '.join(PRESETS)}")
    changes = {k: v for k, v in overrides.items() if v is not None}
    return PRESETS[name].replace(**changes)
