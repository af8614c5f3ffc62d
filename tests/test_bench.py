"""The bench command (issue 4) and the pins that keep the speed work bit-identical.

The pins: short runs of a 20-frame synthetic clip under several configurations (both
algorithms, both presets, the end cap, refinement layers, a tracked root, both colour spaces)
whose estimates, log-likelihoods, weights, particles and rectangles are hashed. The hashes
were taken on the code before the speed changes to likelihood.py and filters.py; a change
that alters a single bit of a run fails here. The numpy backend must reproduce the same runs
bit for bit, and the fast kernels must equal the plain numpy scan exactly.
"""

from __future__ import annotations

import dataclasses
import hashlib

import cv2
import numpy as np
import pytest

from jcmm_viz import filters, likelihood
from jcmm_viz.clip import load_clip
from jcmm_viz.config import TrackerConfig
from jcmm_viz.likelihood import (
    HAVE_NUMBA,
    AppearanceModel,
    ColourBinner,
    FrameBins,
    rect_histograms,
)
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
#: work (commit c4fa81b; spf-robust moved with the depth-branch hysteresis of 188e237), numba
#: and numpy backends alike. After a deliberate change of behaviour, re-pin with
#: ``python tests/test_bench.py`` (it prints the fingerprints).
PINNED = {
    "jcmm-paper": ("paper", dict(particles=40, algorithm="jcmm"), "9d919e1231b15c6e"),
    "jcmm-robust": ("robust", dict(particles=40, algorithm="jcmm"), "2a31e5cc48726f47"),
    "jcmm-robust-no-lookahead": (
        "robust",
        dict(particles=40, algorithm="jcmm", child_lookahead=0.0),
        "397be3c3371fd9fa",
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
        "c5a5da900ab4083b",
    ),
    "jcmm-paper-hsv-cap": (
        "paper",
        dict(particles=30, algorithm="jcmm", colour_space="hsv", end_cap=True),
        "102478a4b54d19f4",
    ),
    "spf-paper": ("paper", dict(particles=8, algorithm="spf"), "ee59bf63aba124ee"),
    "spf-robust": ("robust", dict(particles=8, algorithm="spf"), "833ad9ce49d85da1"),
    "spf-robust-root": (
        "robust",
        dict(particles=4, algorithm="spf", track_root=True),
        "c8046064c84702a0",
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
            for values in (step.log_likelihoods, step.weights, step.particles, step.rects):
                digest.update(np.ascontiguousarray(values).tobytes())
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


# ----------------------------------------------------------------------------- fast kernels


@pytest.mark.skipif(not HAVE_NUMBA, reason="no numba")
def test_on_demand_bins_equal_opencv_on_every_colour() -> None:
    every = np.arange(1 << 24, dtype=np.uint32)
    bgr = np.stack([every >> 16, (every >> 8) & 255, every & 255], -1).astype(np.uint8)
    bgr = bgr.reshape(4096, 4096, 3)
    # hsv: an identity table (hue, saturation, value >> 2) -> code checks the kernel's HSV
    # itself, not only one binner's bins.
    code = np.arange(180 * 256 * 64, dtype=np.int32).reshape(180, 256, 64)
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV).astype(np.int32)
    want = (hsv[..., 0] * 256 + hsv[..., 1]) * 64 + (hsv[..., 2] >> 2)
    rgb = ColourBinner("rgb")
    got = likelihood._lazy_bins_of_every_pixel(bgr, 1, rgb._rgb_lut(), code)
    np.testing.assert_array_equal(got, want)
    got = likelihood._lazy_bins_of_every_pixel(bgr, 0, rgb._rgb_lut(), code[:1, :1, :1])
    np.testing.assert_array_equal(got, rgb(bgr))
    assert likelihood._hsv_replica_ok(ColourBinner("hsv", hs_bins=(7, 3), min_value=10))


def _random_scene(rng, m: int, width: int = 640, height: int = 480):
    bgr = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    a = rng.uniform(-60, [width + 60, height + 60], (m, 2))
    angle = rng.uniform(0, 2 * np.pi, m)
    # Exactly and nearly axis-aligned directions, where the row spans degenerate.
    angle[: m // 8] = rng.integers(0, 4, m // 8) * (np.pi / 2)
    angle[m // 8 : m // 4] = rng.integers(0, 4, m // 8) * (np.pi / 2) + rng.choice(
        [1e-17, -1e-12, 3e-9], m // 8
    )
    length = rng.uniform(0, 180, m)
    b = a + length[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)
    b[:5] = a[:5] + rng.uniform(-0.6, 0.6, (5, 2))  # shorter than MIN_RECT_LENGTH
    return bgr, a, b


@pytest.mark.skipif(not HAVE_NUMBA, reason="no numba")
@pytest.mark.parametrize("colour_space", ["hsv", "rgb"])
def test_lazy_bins_and_row_spans_equal_the_numpy_bounding_box_scan(colour_space) -> None:
    rng = np.random.default_rng(3)
    binner = ColourBinner(colour_space)
    for height in (1.0, 10.0, 27.5):
        bgr, a, b = _random_scene(rng, 600)
        full = binner(bgr)
        want = rect_histograms(full, binner.n_bins, a, b, height, backend="numpy")
        lazy = binner.frame(bgr)
        got = rect_histograms(lazy, binner.n_bins, a, b, height, backend="numba")
        np.testing.assert_array_equal(got, want)  # bit for bit, not approximately
        assert (want.sum(1) > 0).sum() > 300
        np.testing.assert_array_equal(
            rect_histograms(full, binner.n_bins, a, b, height, backend="numba"), want
        )
        # The pixels binned on demand carry binner(bgr)'s bins; the rest are still unknown.
        known = lazy.known()
        np.testing.assert_array_equal(lazy.known_bins()[known], full[known])
        assert 0 < known.mean() < 1 and (lazy.known_bins()[~known] == -1).all()
        # A second pass reads the cache and gives the same histograms.
        np.testing.assert_array_equal(
            rect_histograms(lazy, binner.n_bins, a, b, height, backend="numba"), want
        )
        np.testing.assert_array_equal(lazy.full(), full)
        np.testing.assert_array_equal(
            rect_histograms(lazy, binner.n_bins, a, b, height, backend="numpy"), want
        )


@pytest.mark.skipif(not HAVE_NUMBA, reason="no numba")
def test_frames_sharing_the_binners_buffer_keep_their_own_bins() -> None:
    rng = np.random.default_rng(4)
    binner = ColourBinner("hsv")
    (first, a, b), (second, _, _) = _random_scene(rng, 200), _random_scene(rng, 10)
    want = [
        rect_histograms(binner(x), binner.n_bins, a, b, 10.0, backend="numpy")
        for x in (first, second)
    ]
    old, new = binner.frame(first), binner.frame(second)
    assert old.cache is new.cache and new.generation > old.generation
    for _ in range(2):  # interleaved: each re-bins what the other took over
        np.testing.assert_array_equal(rect_histograms(new, binner.n_bins, a, b, 10.0), want[1])
        np.testing.assert_array_equal(rect_histograms(old, binner.n_bins, a, b, 10.0), want[0])
    assert not (old.known() & new.known()).any()


def test_frame_bins_follow_the_backend() -> None:
    bgr = np.zeros((6, 8, 3), np.uint8)
    binner = ColourBinner("hsv")
    model = AppearanceModel(binner, {}, 10.0, 1.0, False, 8.0, 1.0, backend="numpy")
    assert isinstance(model.frame_bins(bgr), np.ndarray)
    if HAVE_NUMBA:
        numba_model = dataclasses.replace(model, backend="numba")
        frame = numba_model.frame_bins(bgr)
        assert isinstance(frame, FrameBins) and frame.shape == (6, 8)
    with pytest.raises(ValueError, match="BGR"):
        binner.frame(np.zeros((6, 8), np.uint8))


if __name__ == "__main__":  # print the fingerprints of the pinned runs (to re-pin on purpose)
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        clip = load_clip(write_clip(tmp, frames=20, seed=0, motion="frontal")[0])
        backend = sys.argv[1] if len(sys.argv) > 1 else "auto"
        for case in PINNED:
            print(f"{case} {_fingerprint(_events(clip, pinned_config(case), backend))}")
