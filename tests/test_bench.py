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
import inspect
import json
import re
import statistics

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import pinned, simd_kind

from jcmm_viz import bench, filters, likelihood, pipeline
from jcmm_viz.cli.main import cli
from jcmm_viz.clip import load_clip
from jcmm_viz.config import TrackerConfig
from jcmm_viz.likelihood import (
    HAVE_NUMBA,
    AppearanceModel,
    BinCache,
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
    resample_threshold=0.5, root_flow=False,
)  # fmt: skip
ROBUST_KNOBS = dict(
    PAPER_KNOBS, preset="robust", sigma=1600.0, colour_space="hsv", score="log_odds",
    likelihood_lambda=0.03, speed_model="ridge", depth_branch=True, estimate_on_sphere=True,
    child_lookahead=1.0,
)  # fmt: skip
KNOBS = {"paper": PAPER_KNOBS, "robust": ROBUST_KNOBS}

#: name -> (knobs, overrides, {machine kind: sha256[:16] of the run}); measured on the code
#: before the speed work (commit c4fa81b; spf-robust moved with the depth-branch hysteresis of
#: 188e237), numba and numpy backends alike. One digest per kind of machine
#: (:func:`conftest.simd_kind`: the pin clip's rendered bits depend on OpenCV's SIMD kernels):
#: "avx512" taken on the Intel Xeon of the earlier sessions, "avx2" on an AMD EPYC (Zen 3) from
#: the same code (5d0239b), where the "avx512" digests all differ, "avx512-libm" on an AMD EPYC
#: (Zen 5) from 095e00e (its frames are the Xeon's, its ground truth the Zen 3's). After a deliberate change
#: of behaviour, re-pin with ``python tests/test_bench.py`` (it prints the fingerprints and
#: the machine's kind) on each kind.
PINNED = {
    "jcmm-paper": (
        "paper",
        dict(particles=40, algorithm="jcmm"),
        {
            "avx512-libm": "b97ad162c0fbcd2b",
            "avx512": "9d919e1231b15c6e",
            "avx2": "e2647d3fd0a416ad",
        },
    ),
    "jcmm-robust": (
        "robust",
        dict(particles=40, algorithm="jcmm"),
        {
            "avx512-libm": "27a7c43ec35fe7b8",
            "avx512": "2a31e5cc48726f47",
            "avx2": "47b0a040cdfaa4ff",
        },
    ),
    "jcmm-robust-no-lookahead": (
        "robust",
        dict(particles=40, algorithm="jcmm", child_lookahead=0.0),
        {
            "avx512-libm": "dc21a1bae1d77bde",
            "avx512": "397be3c3371fd9fa",
            "avx2": "74ed688492b6c5e2",
        },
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
        {
            "avx512-libm": "f254b7b1749ad866",
            "avx512": "c5a5da900ab4083b",
            "avx2": "cb0c71d13dd471c4",
        },
    ),
    "jcmm-paper-hsv-cap": (
        "paper",
        dict(particles=30, algorithm="jcmm", colour_space="hsv", end_cap=True),
        {
            "avx512-libm": "6701390418e3f7dd",
            "avx512": "102478a4b54d19f4",
            "avx2": "4df2f8be71c54210",
        },
    ),
    "spf-paper": (
        "paper",
        dict(particles=8, algorithm="spf"),
        {
            "avx512-libm": "1770863c220ba9b4",
            "avx512": "ee59bf63aba124ee",
            "avx2": "2e5b87abe054f2e3",
        },
    ),
    "spf-robust": (
        "robust",
        dict(particles=8, algorithm="spf"),
        {
            "avx512-libm": "725f5693eb6b0f39",
            "avx512": "833ad9ce49d85da1",
            "avx2": "b56410faf9dffd18",
        },
    ),
    "spf-robust-root": (
        "robust",
        dict(particles=4, algorithm="spf", track_root=True),
        {
            "avx512-libm": "9996c5c1791e2861",
            "avx512": "c8046064c84702a0",
            "avx2": "75ca6483b0a9c437",
        },
    ),
    # The root predicted from its image motion (root_flow, later than the pins above): taken
    # on the AMD EPYCs only, so skipped on the Xeon's kind until re-pinned there.
    "jcmm-robust-root-flow": (
        "robust",
        dict(
            particles=20, algorithm="jcmm", track_root=True, root_flow=True, root_follow_flow=False
        ),
        {"avx512-libm": "3a4272f82c633f8c", "avx2": "6f2cb06d726364d3"},
    ),
    "spf-robust-root-flow": (
        "robust",
        dict(particles=4, algorithm="spf", track_root=True, root_flow=True, root_follow_flow=False),
        {"avx512-libm": "eb4a36dc366825bd", "avx2": "1f0f3214af0b99e6"},
    ),
    # The root estimated at its image-motion step (root_follow_flow, later again): taken on
    # the AMD EPYC (Zen 5) only.
    "jcmm-robust-root-follow": (
        "robust",
        dict(
            particles=20, algorithm="jcmm", track_root=True, root_flow=True, root_follow_flow=True
        ),
        {"avx512-libm": "5dfbf41d9f854e2c"},
    ),
    "spf-robust-root-follow": (
        "robust",
        dict(particles=4, algorithm="spf", track_root=True, root_flow=True, root_follow_flow=True),
        {"avx512-libm": "edca81b26797c572"},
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
        return [event for event, _ in pipeline.track(clip, config)]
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
    expected = pinned(PINNED[name][2])
    assert len(events) == 20
    assert _fingerprint(events) == expected


@pytest.mark.parametrize(
    ("line", "libm", "kind"),
    [
        ("SSE SSE2 SSE3 *SSE4.1 *SSE4.2 *AVX *FP16 *AVX2 *AVX_VNNI? *AVX512-SKX?", True, "avx2"),
        ("SSE SSE2 SSE3 *SSE4.1 *SSE4.2 *AVX *FP16 *AVX2 *AVX_VNNI? *AVX512-SKX?", False, "avx2"),
        ("SSE SSE2 SSE3 *SSE4.1 *SSE4.2 *AVX *FP16 *AVX2 *AVX512-SKX *AVX512-CLX", False, "avx512"),
        ("SSE SSE2 SSE3 *SSE4.1 *SSE4.2 *AVX *AVX2 *AVX_VNNI *AVX512-SKX", True, "avx512-libm"),
        ("NEON *NEON_DOTPROD *NEON_FP16?", True, None),
    ],
)
def test_the_pins_are_chosen_by_the_machines_kernels(monkeypatch, line, libm, kind) -> None:
    import conftest

    monkeypatch.setattr(cv2, "getCPUFeaturesLine", lambda: line)
    monkeypatch.setattr(conftest, "numpy_trigonometry_is_libm", lambda: libm)
    assert simd_kind() == kind
    pins = {"avx2": "for AVX2", "avx512": "for AVX-512", "avx512-libm": "for AVX-512, libm"}
    if kind is None:
        with pytest.raises(pytest.skip.Exception, match="no pinned bits for this machine"):
            pinned(pins)
    else:
        assert pinned(pins) == pins[kind]


@pytest.mark.parametrize("name", ["jcmm-robust", "spf-paper"])
def test_decoding_in_line_or_ahead_gives_the_pinned_run(pin_clip, name: str) -> None:
    config = pinned_config(name)
    expected = pinned(PINNED[name][2])
    for read_ahead in (0, 1):
        events = [e for e, _ in pipeline.track(pin_clip, config, read_ahead=read_ahead)]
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
    code.flags.writeable = False  # like a binner's tables (the kernel's argument types)
    rgb = ColourBinner("rgb")
    got = likelihood._lazy_bins_of_every_pixel(bgr, rgb.tables._replace(mode=1, hsv_lut=code))
    np.testing.assert_array_equal(got, want)
    got = likelihood._lazy_bins_of_every_pixel(bgr, rgb.tables)
    np.testing.assert_array_equal(got, rgb(bgr))
    hsv_binner = ColourBinner("hsv", hs_bins=(7, 3), min_value=10)
    assert hsv_binner.tables.mode == 1 and likelihood._hsv_replica_ok(hsv_binner.tables)


def _random_scene(rng, m: int, width: int = 640, height: int = 480):
    bgr = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    a = rng.uniform(-60, [width + 60, height + 60], (m, 2))
    angle = rng.uniform(0, 2 * np.pi, m)
    # Exactly and nearly axis-aligned directions, where the row spans degenerate.
    e = m // 8
    angle[:e] = rng.integers(0, 4, e) * (np.pi / 2)
    angle[e : 2 * e] = rng.integers(0, 4, e) * (np.pi / 2) + rng.choice([1e-17, -1e-12, 3e-9], e)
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
def test_frames_sharing_a_bin_cache_keep_their_own_bins() -> None:
    rng = np.random.default_rng(4)
    binner = ColourBinner("hsv")
    (first, a, b), (second, _, _) = _random_scene(rng, 200), _random_scene(rng, 10)
    want = [
        rect_histograms(binner(x), binner.n_bins, a, b, 10.0, backend="numpy")
        for x in (first, second)
    ]
    cache = BinCache()
    old, new = binner.frame(first, cache), binner.frame(second, cache)
    assert old.buffer is new.buffer and new.generation > old.generation
    for _ in range(2):  # interleaved: each re-bins what the other took over
        np.testing.assert_array_equal(rect_histograms(new, binner.n_bins, a, b, 10.0), want[1])
        np.testing.assert_array_equal(rect_histograms(old, binner.n_bins, a, b, 10.0), want[0])
    assert not (old.known() & new.known()).any()


@pytest.mark.skipif(not HAVE_NUMBA, reason="no numba")
def test_parallel_kernel_equals_the_serial_one() -> None:
    rng = np.random.default_rng(5)
    binner = ColourBinner("hsv")
    bgr, a, b = _random_scene(rng, 500)
    outs = []
    for kernel in (likelihood._rect_histograms_numba, likelihood._rect_histograms_parallel):
        frame = binner.frame(bgr)
        source = (frame.buffer, frame.generation, frame.bgr, binner.tables)
        outs.append(kernel(likelihood._kernel_args(*source, a, b, 5.0, binner.n_bins)))
    np.testing.assert_array_equal(outs[0], outs[1])
    assert (outs[0].sum(1) > 0).sum() > 250


@pytest.mark.skipif(not HAVE_NUMBA, reason="no numba")
def test_the_kernels_take_one_argument_pack_built_in_one_place(monkeypatch) -> None:
    kernels = [likelihood._rect_histograms_numba, likelihood._rect_histograms_parallel]
    for kernel in kernels:
        assert list(inspect.signature(kernel.py_func).parameters) == ["args"]
    one = inspect.signature(likelihood._one_rectangle.py_func).parameters
    assert list(one) == ["i", "args", "weights"]
    fields = likelihood._KernelArgs._fields
    assert fields[3:8] == likelihood.BinTables._fields  # the binner's tables, spliced in
    assert inspect.getsource(likelihood).count("_KernelArgs(") == 1  # in _kernel_args
    # Every numba call of rect_histograms, serial or shared, plain or on-demand bins, packs
    # its arguments there.
    binner = ColourBinner("hsv")  # its replica check packs its arguments there too
    builder, packed = likelihood._kernel_args, []

    def counted(*source):
        packed.append(source[1])  # the generation
        return builder(*source)

    monkeypatch.setattr(likelihood, "_kernel_args", counted)
    bgr, a, b = _random_scene(np.random.default_rng(6), likelihood.PARALLEL_MIN_RECTANGLES)
    for bins in (binner(bgr), binner.frame(bgr)):
        for m in (10, len(a)):
            rect_histograms(bins, binner.n_bins, a[:m], b[:m], 10.0, backend="numba")
    assert packed == [0, 0, 1, 1]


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


# ----------------------------------------------------------------------------- the command


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A 12-frame frontal clip bundle."""
    video, _ = write_clip(tmp_path_factory.mktemp("tiny"), frames=12, seed=0, motion="frontal")
    return video


@pytest.fixture(scope="module")
def bench_out(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench-out")
    args = ["bench", str(tiny), "--particles", "5,10", "--repeats", "2", "--jobs", "1"]
    result = CliRunner().invoke(cli, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out, result


NUMBER = re.compile(r"\|\s*-?\d+\.\d+")


def _table_rows(text: str, title: str) -> list[str]:
    """The body rows of the markdown table under the heading starting with ``title``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"### {title}"))
    rows = []
    for line in lines[start + 1 :]:
        if line.startswith("#"):
            break
        if line.startswith("|") and not line.startswith("|---"):
            rows.append(line)
    return rows[1:]  # without the header


@pytest.mark.parametrize("preset_name", ["paper", "robust"])
def test_bench_writes_the_three_tables_with_numbers(bench_out, preset_name) -> None:
    out, result = bench_out
    text = (out / preset_name / "tables.md").read_text()
    assert text in result.output  # printed too
    t1, t2, t3 = (_table_rows(text, f"Table {i}") for i in (1, 2, 3))
    assert [r.split("|")[2].strip() for r in t1[:6]] == ["Mean", "Std"] * 3
    assert all(len(NUMBER.findall(r)) == 2 for r in t1)  # N = 10 and 5
    assert "20 (N=10)" in text and "10 (N=5)" in text  # K*N columns, largest first
    times = [r for r in t2 if "Time (ms)" in r]
    assert len(times) == 2 and all(len(NUMBER.findall(r)) == 2 for r in times)
    counts = [r for r in t2 if "Particle count" in r]
    assert counts[0].split("|")[3:5] == [" 20 ", " 10 "] and counts[1].split("|")[3:5] == [
        " 100 ",
        " 25 ",
    ]
    assert all(len(NUMBER.findall(r)) == 4 for r in t3)  # 2 N x 2 algorithms
    for label in ("3D mean (mm)", "reprojection (px)", "lost (%)"):
        assert any(label in r for r in t1) and any(label in r for r in t3)
    assert "2009 dual-core" in text
    growth = next(line for line in text.splitlines() if line.startswith("Growth"))
    assert re.search(r"JCMMPF -?[\d.]+ ms [+-] [\d.]+ µs × K\*N; SPF .* × N\^K\.$", growth)


def test_bench_results_equal_a_direct_run(bench_out, tiny) -> None:
    from jcmm_viz.config import preset
    from jcmm_viz.pipeline import run

    out, _ = bench_out
    clip = load_clip(tiny)
    for preset_name in ("paper", "robust"):
        doc = json.loads((out / preset_name / "results.json").read_text())
        assert doc["schema"] == "jcmm-bench/1" and doc["machine"]["nproc"] >= 1
        (entry,) = doc["clips"]
        assert entry["joint"] == "right_wrist" and entry["tracked_joints"] == 2
        seen = set()
        for s in entry["settings"]:
            config = preset(
                preset_name, particles=s["particles_per_joint"], algorithm=s["algorithm"]
            )
            direct = run(clip, config, start=0, stop=12)
            want = {k: v.as_dict() for k, v in direct.metrics.summary().items()}
            assert s["per_joint"] == json.loads(json.dumps(want))
            assert s["frames"] == [0, 12] and s["tracked_frames"] == 12
            assert len(s["repeats"]) == 2
            assert s["ms_per_frame"]["tracking"] == statistics.median(
                r["tracking"] for r in s["repeats"]
            )
            per_frame = direct.metrics.per_frame_3d()
            np.testing.assert_allclose(s["per_frame_3d"]["right_wrist"], per_frame[:, 2])
            assert s["particles"] == (
                2 * s["particles_per_joint"]
                if s["algorithm"] == "jcmm"
                else s["particles_per_joint"] ** 2
            )
            seen.add((s["algorithm"], s["particles_per_joint"]))
        assert seen == {("jcmm", 5), ("jcmm", 10), ("spf", 5), ("spf", 10)}
        for alg, count in (("jcmm", lambda n: 2 * n), ("spf", lambda n: n**2)):
            tracking = {
                s["particles_per_joint"]: s["ms_per_frame"]["tracking"]
                for s in entry["settings"]
                if s["algorithm"] == alg
            }
            fit = entry["growth"][alg]["ours"]  # two points: the line through them
            slope = (tracking[10] - tracking[5]) / (count(10) - count(5))
            assert fit["per_particle_ms"] == pytest.approx(slope, rel=1e-9, abs=1e-12)
            assert fit["r2"] is None and entry["growth"][alg]["paper"] is None  # no N=5, 10


@pytest.mark.parametrize("preset_name", ["paper", "robust"])
def test_bench_plots_are_images(bench_out, preset_name) -> None:
    out, _ = bench_out
    names = sorted(p.name for p in (out / preset_name).glob("*.png"))
    assert names == ["bench_error_clip.png", "bench_time.png"]
    for name in names:
        image = cv2.imread(str(out / preset_name / name))
        assert image is not None and image.shape[0] > 300 and image.shape[1] > 600
        assert image.std() > 10  # something was drawn


def test_bench_spf_frames_limits_spf_and_table3_compares_the_same_frames(tiny, tmp_path) -> None:
    from jcmm_viz.config import preset
    from jcmm_viz.pipeline import run

    args = ["bench", str(tiny), "-n", "4", "--presets", "robust", "--repeats", "1"]
    result = CliRunner().invoke(cli, [*args, "--spf-frames", "6", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    text = (tmp_path / "robust" / "tables.md").read_text()
    assert "SPF ran on frames 0..5 only (`--spf-frames`)" in text
    doc = json.loads((tmp_path / "robust" / "results.json").read_text())
    settings = {s["algorithm"]: s for s in doc["clips"][0]["settings"]}
    assert settings["spf"]["frames"] == [0, 6] and settings["jcmm"]["frames"] == [0, 12]
    clip = load_clip(tiny)
    short = run(clip, preset("robust", particles=4), start=0, stop=6).metrics.summary()
    want = json.loads(json.dumps({k: v.as_dict() for k, v in short.items()}))
    assert settings["jcmm"]["per_joint_spf_frames"] == want
    table3 = _table_rows(text, "Table 3")
    x_mean = [c.strip() for c in table3[0].split("|")[3:5]]
    assert x_mean == [
        f"{want['right_wrist']['mean'][0]:.2f}",
        f"{settings['spf']['per_joint']['right_wrist']['mean'][0]:.2f}",
    ]


def test_bench_jobs_run_clips_in_parallel_with_the_same_results(tiny, tmp_path) -> None:
    other, _ = write_clip(tmp_path / "other", frames=8, seed=1, motion="frontal")
    args = ["bench", str(tiny), str(other), "-n", "4,6", "--presets", "robust", "--repeats", "2"]
    docs = {}
    for jobs in ("1", "2"):
        out = tmp_path / f"jobs{jobs}"
        result = CliRunner().invoke(cli, [*args, "--jobs", jobs, "--out", str(out)])
        assert result.exit_code == 0, result.output
        assert result.output.count("] ") >= 16  # 2 clips x 2 N x 2 algorithms x 2 repeats
        docs[jobs] = json.loads((out / "robust" / "results.json").read_text())
    assert docs["2"]["jobs"] == 2 and docs["1"]["jobs"] == 1

    def accuracy(doc):
        return {
            (c["path"], s["algorithm"], s["particles_per_joint"]): (
                s["fingerprint"],
                s["per_joint"],
            )
            for c in doc["clips"]
            for s in c["settings"]
        }

    assert len(accuracy(docs["1"])) == 8
    assert accuracy(docs["2"]) == accuracy(docs["1"])


@pytest.mark.parametrize(
    ("args", "phrase"),
    [
        (["--particles", "0,5"], "at least 1"),
        (["--particles", "a,b"], "not a comma-separated list of integers"),
        (["--particles", "5,5"], "twice"),
        (["--particles", "1_0"], "not a comma-separated list of integers"),
        (["--repeats", "1_0"], "'1_0' is not a whole number (no underscores)"),
        (["--algorithms", "jcmm,foo"], "subset of jcmm, spf"),
        (["--presets", "fast"], "subset of paper, robust"),
        (["--repeats", "0"], "at least 1"),
        (["--jobs", "0"], "at least 1"),
        (["--spf-frames", "0"], "at least 1"),
        (["--frames", "9:3"], "is empty (it needs A < B)"),
        (["--frames", "40:50"], "starts at frame 40, but the video has 12 frames"),
        (["--particles", "2000"], "combinations, over the limit"),
        (["--plots", "svg"], "Invalid value for '--plots'"),
    ],
)
def test_bench_bad_options_fail_with_one_line(tiny, tmp_path, args, phrase) -> None:
    result = CliRunner().invoke(cli, ["bench", str(tiny), *args, "--out", str(tmp_path / "o")])
    assert result.exit_code == 2, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("Error: ")]
    assert len(errors) == 1 and phrase in errors[0], result.output
    assert "Traceback" not in result.output and not (tmp_path / "o").exists()


def test_bench_bad_clip_fails_with_one_line(tiny, tmp_path) -> None:
    missing = tmp_path / "missing.avi"
    result = CliRunner().invoke(
        cli, ["bench", str(tiny), str(missing), "--out", str(tmp_path / "o")]
    )
    assert result.exit_code == 1, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("Error: ")]
    assert len(errors) == 1 and "missing" in errors[0], result.output
    assert not (tmp_path / "o").exists()
    result = CliRunner().invoke(cli, ["bench", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "Missing argument 'CLIPS...'" in result.output


def test_repeats_that_disagree_are_refused() -> None:
    task = bench.Task("c.avi", None, "robust", "jcmm", 5, 0, 10, 0)
    errors = np.zeros((3, 3, 3))
    one = bench.Measurement(
        task,
        ("a", "b", "c"),
        [1, 2, 3],
        errors,
        np.zeros((3, 3)),
        4,
        1.0,
        1.0,
        1.0,
        1.0,
        1.0,
        "aaaa",
    )
    other = dataclasses.replace(one, task=dataclasses.replace(task, repeat=1), fingerprint="bbbb")
    assert (
        len(bench.collect([one, dataclasses.replace(other, fingerprint="aaaa")], {"c.avi": 2})) == 1
    )
    with pytest.raises(bench.BenchError, match="repeats disagree"):
        bench.collect([one, other], {"c.avi": 2})


def test_schedule_runs_round_by_round_slowest_first() -> None:
    tasks = [
        bench.Task(clip, None, "robust", algorithm, n, 0, 10, repeat)
        for clip in ("a.avi", "b.avi")
        for algorithm in ("jcmm", "spf")
        for n in (50, 200)
        for repeat in range(3)
    ]
    order = bench.schedule(tasks)
    assert sorted(order, key=tasks.index) == tasks  # the same tasks, each once
    assert [t.repeat for t in order] == [0] * 8 + [1] * 8 + [2] * 8
    # By cost: SPF's N^K combinations (40000, 2500), then JCMMPF's N (200, 50).
    first_round = [(t.algorithm, t.particles) for t in order[:8]]
    expected = [("spf", 200), ("spf", 50), ("jcmm", 200), ("jcmm", 50)]
    assert first_round == [setting for setting in expected for _ in range(2)]
    # Every round runs the settings in the same order.
    assert [t.key for t in order[:8]] == [t.key for t in order[8:16]] == [t.key for t in order[16:]]


def test_growth_fit_recovers_a_line_and_measures_the_misfit() -> None:
    fit = bench.growth_fit([100, 200, 300, 400], [2.5, 3.0, 3.5, 4.0])
    assert fit["fixed_ms"] == pytest.approx(2.0) and fit["per_particle_ms"] == pytest.approx(0.005)
    assert fit["r2"] == pytest.approx(1.0) and fit["points"] == 4
    # The paper's JCMMPF (Table 2): roughly a line in K*N, with a large fixed part.
    paper = bench.growth_fit([100, 200, 300, 400], [878, 1882, 2066, 3029])
    # By hand: Sxy = 331850, Sxx = 50000, so 6.637 ms per particle and 1963.75 - 250 * 6.637.
    assert paper["per_particle_ms"] == pytest.approx(6.637)
    assert paper["fixed_ms"] == pytest.approx(304.5)
    assert paper["r2"] == pytest.approx(0.945, abs=1e-3)
    two = bench.growth_fit([10, 20], [1.0, 3.0])
    assert two["per_particle_ms"] == pytest.approx(0.2) and two["r2"] is None
    assert bench.growth_fit([10, 10], [1.0, 2.0]) is None
    assert bench.growth_fit([10, 20, 30], [1.0, 1.0, 1.0])["r2"] is None
    assert bench._growth_text(fit, "K*N") == "2.00 ms + 5.00 µs × K*N (R² 1.000)"
    assert bench._growth_text(two, "N^K") == "-1.00 ms + 200 µs × N^K"
    with pytest.raises(ValueError, match="equal 1-D shapes"):
        bench.growth_fit([1, 2, 3], [1.0, 2.0])


def test_time_panels_draw_each_algorithm_against_its_particle_count() -> None:
    # Two clips whose times lie exactly on 1 ms + 5 us per particle (JCMMPF, K*N) and
    # 2 ms + 3 us per combination (SPF, N^2): the pooled growth line must be that line.
    def measurement(clip: str, algorithm: str, n: int) -> bench.Measurement:
        count = 2 * n if algorithm == "jcmm" else n**2
        ms = 1.0 + 0.005 * count if algorithm == "jcmm" else 2.0 + 0.003 * count
        task = bench.Task(clip, None, "robust", algorithm, n, 0, 4, 0)
        errors = np.zeros((3, 3, 3))
        return bench.Measurement(
            task, ("a", "b", "c"), [1, 2, 3], errors, np.zeros((3, 3)), 3, ms, ms, ms, ms, 1.0, "f"
        )

    clips = {c: dict(joint="c", tracked=2, start=0, stop=4) for c in ("x.avi", "y.avi")}
    runs = [measurement(c, alg, n) for c in clips for alg in ("jcmm", "spf") for n in (10, 20, 40)]
    blocks, _ = bench.make_blocks(bench.collect(runs, {c: 2 for c in clips}), clips)
    log_panel, jcmm_panel, spf_panel = bench.time_panels(blocks, "robust")
    assert log_panel.logx and log_panel.logy and not jcmm_panel.logx and not spf_panel.logy
    assert jcmm_panel.title == "JCMMPF against K*N (robust): 1.00 ms + 5.00 µs × K*N (R² 1.000)"
    assert spf_panel.title == "SPF against N^2 (robust): 2.00 ms + 3.00 µs × N^2 (R² 1.000)"
    for panel, counts in ((jcmm_panel, [20, 40, 80]), (spf_panel, [100, 400, 1600])):
        *clip_lines, fit = panel.series
        assert [line.label.split()[-1] for line in clip_lines] == ["x", "y"]
        assert all(list(line.x) == counts for line in clip_lines)
        assert fit.label == "least-squares line" and list(fit.x) == [counts[0], counts[-1]]
        np.testing.assert_allclose(fit.y, [clip_lines[0].y[0], clip_lines[0].y[-1]])


def test_plot_helpers() -> None:
    assert bench._log_ticks(40, 250) == [50, 100, 200]
    assert bench._log_ticks(1, 20000) == [1, 10, 100, 1000, 10000]
    assert bench._nice_ticks(0, 100) == [0, 20, 40, 60, 80, 100]
    assert bench.clip_labels(["a/clip.avi", "b/clip.avi"]) == {
        "a/clip.avi": "a-clip",
        "b/clip.avi": "b-clip",
    }
    assert bench.focus_joint(("s", "e", "w"), (-1, 0, 1)) == "w"


@pytest.mark.skipif(not bench.have_matplotlib(), reason="matplotlib is optional")
def test_matplotlib_plots(tmp_path) -> None:  # pragma: no cover - when matplotlib is there
    panel = bench.Panel(
        "t", "x", "y", [bench.Series([1, 2, 4], [1, 3, 9], "s", (200, 0, 0))], True, True
    )
    assert bench.save_figure(tmp_path / "p.png", [panel], "title", "matplotlib") == "matplotlib"
    assert cv2.imread(str(tmp_path / "p.png")) is not None


if __name__ == "__main__":  # print the fingerprints of the pinned runs (to re-pin on purpose)
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        clip = load_clip(write_clip(tmp, frames=20, seed=0, motion="frontal")[0])
        backend = sys.argv[1] if len(sys.argv) > 1 else "auto"
        from conftest import simd_kind

        print(f"machine kind {simd_kind()}")
        for case in PINNED:
            print(f"{case} {_fingerprint(_events(clip, pinned_config(case), backend))}")


# ----------------------------------------------------------------------------- --views


@pytest.fixture(scope="module")
def three_views(tmp_path_factory):
    """A 10-frame frontal clip filmed by 3 cameras (jcmm-clip/2)."""
    _, sidecar = write_clip(
        tmp_path_factory.mktemp("views"), frames=10, seed=0, motion="frontal", views=3
    )
    return sidecar


def test_bench_views_reports_each_view_count(three_views, tmp_path) -> None:
    out = tmp_path / "o"
    args = ["bench", str(three_views), "--views", "1,3", "-n", "8", "--algorithms", "jcmm"]
    args += ["--presets", "robust", "--repeats", "1", "--out", str(out)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    tables = (out / "robust" / "tables.md").read_text()
    assert "## What each camera adds (JCMMPF)" in tables
    one, three = f"`{three_views} [1 view: C1]`", f"`{three_views} [3 views: C1,C2,C3]`"
    rows = [
        line
        for line in tables.splitlines()
        if line.startswith(f"| {one}") or line.startswith(f"| {three}")
    ]
    assert len(rows) == 2 and all("| 8 |" in row for row in rows)
    assert f"## Clip {one}" in tables and f"## Clip {three}" in tables
    document = json.loads((out / "robust" / "results.json").read_text())
    labels = sorted(c["label"] for c in document["clips"])
    assert labels == ["clip-1views", "clip-3views"]
    assert (out / "robust" / "bench_error_clip-3views.png").exists()


def test_bench_views_past_the_clips_views_is_refused(three_views, tmp_path) -> None:
    args = ["bench", str(three_views), "--views", "2,4", "--out", str(tmp_path / "o")]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2
    assert "has 3 views, fewer than 4" in result.output
    assert not (tmp_path / "o").exists()
