"""The bench command (issue 4) and the pins that keep the speed work bit-identical.

The pins: short runs of a 20-frame synthetic clip under several configurations (both
algorithms, both presets, the end cap, refinement layers, a tracked root, both colour spaces)
whose estimates, log-likelihoods and weights are hashed. The hashes were taken before any
speed change to likelihood.py and filters.py; a change that alters a single bit of a run
fails here. The numpy backend must reproduce the same runs bit for bit.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

from jcmm_viz import filters
from jcmm_viz.clip import load_clip
from jcmm_viz.config import TrackerConfig
from jcmm_viz.likelihood import HAVE_NUMBA
from jcmm_viz.synth import write_clip

# ----------------------------------------------------------------------------- pins

#: The presets' tuning knobs as they were when the runs were pinned, so that a later change of
#: a preset's defaults does not move the pins (a knob missing from TrackerConfig is dropped).
PAPER_KNOBS = dict(
    preset="paper", track_root=False, sigma=40.0, root_sigma=40.0, arm_height=10.0,
    colour_space="rgb", rgb_bins=8, hs_bins=(12, 4), v_bins=4, score="bhattacharyya",
    likelihood_lambda=20.0, end_cap=False, end_cap_length=8.0, end_cap_weight=20.0,
    speed_model="lsq", speed_window=10, ridge=5.0, max_speed=60.0, depth_branch=False,
    estimate_on_sphere=False, child_lookahead=0.0, refine_layers=0, refine_shrink=0.5,
    resample_threshold=0.5,
)  # fmt: skip
ROBUST_KNOBS = dict(
    PAPER_KNOBS, preset="robust", sigma=1600.0, colour_space="hsv", score="log_odds",
    likelihood_lambda=0.03, speed_model="ridge", depth_branch=True, estimate_on_sphere=True,
    child_lookahead=1.0,
)  # fmt: skip
KNOBS = {"paper": PAPER_KNOBS, "robust": ROBUST_KNOBS}

#: name -> (knobs, overrides, sha256[:16] of the run); measured on the code before the speed
#: work (commit 40a72cc), numba and numpy backends alike.
PINNED = {
    "jcmm-paper": ("paper", dict(particles=40, algorithm="jcmm"), "2815d0f552f60bbb"),
    "jcmm-robust": ("robust", dict(particles=40, algorithm="jcmm"), "cefc064385627155"),
    "jcmm-robust-no-lookahead": (
        "robust",
        dict(particles=40, algorithm="jcmm", child_lookahead=0.0),
        "9f644e3d17b1d8bb",
    ),
    "jcmm-robust-cap-refine-root-rgb": (
        "robust",
        dict(
            particles=20,
            algorithm="jcmm",
            end_cap=True,
            refine_layers=1,
            track_root=True,
            colour_space="rgb",
        ),
        "60bab39b622fce5f",
    ),
    "jcmm-paper-hsv-cap": (
        "paper",
        dict(particles=30, algorithm="jcmm", colour_space="hsv", end_cap=True),
        "95a85b882c318d53",
    ),
    "spf-paper": ("paper", dict(particles=8, algorithm="spf"), "2a1e875a773f9d7b"),
    "spf-robust": ("robust", dict(particles=8, algorithm="spf"), "fcb5612ce3700e7d"),
    "spf-robust-root": (
        "robust",
        dict(particles=4, algorithm="spf", track_root=True),
        "dfcfe48aa494fb17",
    ),
}


def pinned_config(name: str) -> TrackerConfig:
    knobs, overrides, _ = PINNED[name]
    fields = {f.name for f in dataclasses.fields(TrackerConfig)}
    values = {k: v for k, v in KNOBS[knobs].items() if k in fields}
    return TrackerConfig(**values).replace(**overrides)


@pytest.fixture(scope="module")
def pin_clip(tmp_path_factory):
    out = tmp_path_factory.mktemp("pin")
    video, _ = write_clip(out, frames=20, seed=0, motion="frontal")
    return load_clip(video)


def _events(clip, config, backend: str = "auto"):
    """The events of a whole-clip track with the appearance model on ``backend``."""
    original = filters.ArmModel.build

    def build(*args, **kwargs):
        model = original(*args, **kwargs)
        if backend == "auto":
            return model
        appearance = dataclasses.replace(model.appearance, backend=backend)
        return dataclasses.replace(model, appearance=appearance)

    filters.ArmModel.build = build
    try:
        return [event for event, _ in filters.track(clip, config)]
    finally:
        filters.ArmModel.build = original


def _fingerprint(events) -> str:
    digest = hashlib.sha256()
    for event in events:
        digest.update(np.ascontiguousarray(event.estimate).tobytes())
        for step in event.joints:
            digest.update(np.ascontiguousarray(step.log_likelihoods).tobytes())
            digest.update(np.ascontiguousarray(step.weights).tobytes())
    return digest.hexdigest()[:16]


BACKENDS = [
    "numpy",
    pytest.param("auto", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="no numba")),
]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", sorted(PINNED))
def test_runs_are_bit_identical_to_the_pinned_runs(pin_clip, name: str, backend: str) -> None:
    events = _events(pin_clip, pinned_config(name), backend)
    expected = PINNED[name][2]
    assert len(events) == 20
    assert _fingerprint(events) == expected


if __name__ == "__main__":  # print the fingerprints of the pinned runs (to re-pin on purpose)
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        clip = load_clip(write_clip(tmp, frames=20, seed=0, motion="frontal")[0])
        backend = sys.argv[1] if len(sys.argv) > 1 else "auto"
        for case in PINNED:
            print(f"{case} {_fingerprint(_events(clip, pinned_config(case), backend))}")
