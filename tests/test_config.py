"""Unit tests of jcmm_viz.config: presets, the ablation switches, validation."""

from __future__ import annotations

import dataclasses

import pytest

from jcmm_viz.config import PRESETS, ROBUST_SWITCHES, TrackerConfig, preset

#: Where robust departs from the paper (docs/tracker.md's ablation table).
EXPECTED_SWITCHES = {
    "sigma",
    "colour_space",
    "score",
    "likelihood_lambda",
    "speed_model",
    "depth_branch",
    "estimate_on_sphere",
    "multi_view_lookahead",
    "arm_height",
    "multi_view_arm_height",
    "track_moving_root",
    "max_image_side",
    "foreground",
    "multi_view_trim",
    "multi_view_row_step",
    "row_step",
    "root_flow",
    "moving_root_follow_flow",
}


def test_presets_exist() -> None:
    assert set(PRESETS) == {"paper", "robust"}
    assert PRESETS["paper"].preset == "paper"
    assert PRESETS["robust"].preset == "robust"
    assert preset("paper") == PRESETS["paper"]
    assert preset("robust") == PRESETS["robust"] == TrackerConfig()


def test_paper_preset_follows_the_paper() -> None:
    cfg = preset("paper")
    assert cfg.sigma == 40.0  # "the value of constant is 40"
    assert cfg.arm_height == 10.0  # "ArmHeight=10"
    assert cfg.colour_space == "rgb"
    assert cfg.speed_model == "lsq"
    assert cfg.end_cap is False
    assert cfg.depth_branch is False
    assert cfg.estimate_on_sphere is False
    assert cfg.algorithm == "jcmm"
    assert cfg.track_root is False


def test_robust_preset_values() -> None:
    cfg = preset("robust")
    assert cfg.sigma == 1600.0
    assert cfg.colour_space == "hsv"
    assert cfg.score == "log_odds"
    assert cfg.likelihood_lambda == 0.03
    assert cfg.speed_model == "ridge"
    assert cfg.end_cap is False
    assert cfg.depth_branch is True
    assert cfg.estimate_on_sphere is True
    assert cfg.max_speed == 60.0


def test_robust_switches_list_exactly_the_differing_fields() -> None:
    paper, robust = PRESETS["paper"], PRESETS["robust"]
    differing = {
        f.name
        for f in dataclasses.fields(TrackerConfig)
        if getattr(paper, f.name) != getattr(robust, f.name)
    }
    assert set(ROBUST_SWITCHES) == EXPECTED_SWITCHES
    assert set(ROBUST_SWITCHES) == differing - {"preset"}
    assert len(ROBUST_SWITCHES) == len(set(ROBUST_SWITCHES))
    # Flipping every switch turns one preset into the other (but for the label).
    flipped = paper.replace(**{name: getattr(robust, name) for name in ROBUST_SWITCHES})
    assert flipped == robust.replace(preset="paper")


@pytest.mark.parametrize(
    "field, value",
    [
        ("algorithm", "kalman"),
        ("particles", 0),
        ("particles", -5),
        ("sigma", -1.0),
        ("sigma", float("nan")),
        ("arm_height", 0.0),
        ("arm_height", -10.0),
        ("colour_space", "lab"),
        ("speed_model", "kalman"),
        ("speed_window", 1),
        ("resample_threshold", -0.1),
        ("resample_threshold", 1.5),
        ("refine_shrink", 0.0),
        ("refine_layers", -1),
        ("likelihood_lambda", 0.0),
        ("rgb_bins", 0),
        ("hs_bins", (0, 4)),
        ("hs_bins", (12, 0)),
        ("v_bins", -1),
    ],
)
def test_invalid_values_raise(field: str, value) -> None:
    with pytest.raises(ValueError):
        TrackerConfig(**{field: value})
    with pytest.raises(ValueError):
        preset("paper", **{field: value})


@pytest.mark.parametrize(
    "field, value",
    [
        ("sigma", 0.0),
        ("resample_threshold", 0.0),
        ("resample_threshold", 1.0),
        ("child_lookahead", 0.0),
        ("speed_window", 2),
        ("v_bins", 0),
        ("particles", 1),
    ],
)
def test_boundary_values_are_accepted(field: str, value) -> None:
    assert getattr(TrackerConfig(**{field: value}), field) == value


def test_preset_overrides_ignore_none() -> None:
    cfg = preset("paper", sigma=None, particles=250, speed_model=None, end_cap=True)
    assert cfg.sigma == 40.0
    assert cfg.speed_model == "lsq"
    assert cfg.particles == 250
    assert cfg.end_cap is True
    assert cfg.preset == "paper"
    # The stored presets are not modified.
    assert PRESETS["paper"].particles == 100 and PRESETS["paper"].end_cap is False
    # False and 0 are real overrides, not "unset".
    cfg = preset("robust", end_cap=False, seed=0, sigma=0.0)
    assert cfg.end_cap is False and cfg.sigma == 0.0


def test_preset_rejects_unknown_names() -> None:
    with pytest.raises(ValueError, match=r"unknown preset 'fast'.*paper, robust"):
        preset("fast")
    with pytest.raises(ValueError, match="unknown preset"):
        preset("Paper")


def test_preset_unknown_override_field_is_a_type_error() -> None:
    # dataclasses.replace raises TypeError for a field that does not exist.
    with pytest.raises(TypeError):
        preset("paper", sigmaa=3.0)


def test_config_is_frozen_and_serialisable() -> None:
    cfg = preset("robust")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.sigma = 1.0  # type: ignore[misc]
    data = cfg.as_dict()
    assert data["hs_bins"] == [12, 4]
    assert data["sigma"] == 1600.0 and data["preset"] == "robust"
    assert set(data) == {f.name for f in dataclasses.fields(TrackerConfig)}
    assert TrackerConfig(**{**data, "hs_bins": tuple(data["hs_bins"])}) == cfg


def test_docs_knob_table_is_the_declared_one() -> None:
    from pathlib import Path

    from jcmm_viz.config import knob_table

    text = (Path(__file__).parents[1] / "docs" / "tracker.md").read_text()
    start = text.index("<!-- knob-table")
    body = text[text.index("\n", start) + 1 : text.index("<!-- /knob-table -->")]
    assert body.strip() == knob_table().strip(), "regenerate with jcmm_viz.config.knob_table()"


def test_every_knob_has_one_cli_option_made_from_its_declaration() -> None:
    import click

    from jcmm_viz.cli.track import track
    from jcmm_viz.config import KNOBS

    options = {p.name: p for p in track.params if isinstance(p, click.Option)}
    for name, declared in KNOBS.items():
        option = options[name]
        assert declared.flag in option.opts
        if declared.kind == "choice":
            assert sorted(option.type.choices) == sorted(declared.choices)
        if name != "preset":
            assert declared.help.rstrip(".") in option.help
            assert option.default is None  # the preset's value applies


@pytest.mark.parametrize(
    "field, value, phrase",
    [
        ("sigma", float("inf"), "sigma must be finite"),
        ("likelihood_lambda", float("inf"), "likelihood_lambda must be finite"),
        ("seed", -1, "seed must be in [0, 2^63)"),
        ("seed", 2**63, "seed must be in [0, 2^63)"),
        ("particles", 2.5, "particles must be a whole number"),
        ("depth_branch", 1, "depth_branch must be on or off"),
        ("resample_threshold", 2.0, "resample_threshold must be between 0 and 1"),
        ("root_step_bound", 0.0, "root_step_bound must be > 0"),
    ],
)
def test_declared_ranges_refuse_with_the_knob_named(field, value, phrase) -> None:
    from jcmm_viz.config import ConfigError

    with pytest.raises(ConfigError) as info:
        TrackerConfig(**{field: value})
    assert phrase in str(info.value)


def test_seed_bounds_are_inclusive_below_and_exclusive_above() -> None:
    assert TrackerConfig(seed=0).seed == 0
    assert TrackerConfig(seed=2**63 - 1).seed == 2**63 - 1


def test_parse_overrides_types_each_value_as_its_knob() -> None:
    from jcmm_viz.config import ConfigError, parse_overrides

    got = parse_overrides(
        ["foreground=off", "edge_weight=0.03", "particles=300", "hs_bins=12x4",
         "colour_space=rgb", "track_root=1", "background_share=0.4"]
    )  # fmt: skip
    assert got == {
        "foreground": False, "edge_weight": 0.03, "particles": 300, "hs_bins": (12, 4),
        "colour_space": "rgb", "track_root": True, "background_share": 0.4,
    }  # fmt: skip
    assert type(got["particles"]) is int and type(got["edge_weight"]) is float
    assert parse_overrides(["hs_bins=6,2"]) == {"hs_bins": (6, 2)}
    assert preset("robust", **parse_overrides(["root_context=1"])).root_context == 1.0
    for bad, words in (
        ("nonsense=1", "expected FIELD=VALUE"),
        ("particles", "expected FIELD=VALUE"),
        ("preset=paper", "expected FIELD=VALUE"),
        ("foreground=maybe", "foreground is an on/off knob"),
        ("particles=2.5", "particles is a whole-number knob"),
    ):
        with pytest.raises(ConfigError, match=words):
            parse_overrides([bad])
