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
from jcmm_viz.config import preset
from jcmm_viz.likelihood import HAVE_NUMBA
from jcmm_viz.synth import write_clip

# ----------------------------------------------------------------------------- pins

#: name -> (preset, overrides, sha256[:16] of the run); measured on the code before the speed
#: work (commit 4952422), numba and numpy backends alike.
PINNED = {
    "jcmm-paper": ("paper", dict(particles=40, algorithm="jcmm"), "2815d0f552f60bbb"),
    "jcmm-robust": ("robust", dict(particles=40, algorithm="jcmm"), "9f644e3d17b1d8bb"),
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
        "863f4ecf7d1f1e82",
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
    preset_name, overrides, expected = PINNED[name]
    events = _events(pin_clip, preset(preset_name, **overrides), backend)
    assert len(events) == 20
    assert _fingerprint(events) == expected
