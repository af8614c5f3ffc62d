"""Shared fixtures: tiny clip bundles rendered on the fly, and the machine's kind of pinned bits."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import cv2
import numpy as np
import pytest

from jcmm_viz.camera import Camera

T = TypeVar("T")


def simd_kind() -> str | None:
    """The kind of machine whose pinned bits this one gives, by the widest SIMD kernels OpenCV
    dispatches to here and, with AVX-512, by numpy's trigonometry: ``"avx512"`` (the Intel
    Xeon of the first sessions), ``"avx512-libm"`` (AVX-512 with numpy's ``sin``/``cos``
    those of the C library, an AMD EPYC Zen 5) or ``"avx2"`` (an AMD EPYC Zen 3); None for any
    other kind, or one whose OpenCV was built with them as its baseline.

    The synthetic renderer's float ``cv2.resize`` and ``cv2.GaussianBlur`` round differently
    in OpenCV's AVX-512 kernels than in its AVX2 ones, so a rendered clip, and so a run on it,
    has other bits on an Intel Xeon with AVX-512 than on an AMD EPYC without (measured:
    ``cv2.setUseOptimized(False)`` changes the rendered frames too). The trajectory's last
    digits follow numpy's ``sin`` and ``cos``: on the Zen 5 the frames are the Xeon's and the
    ground truth the Zen 3's. The tracker itself does not care: on one video it gives the same
    bits with OpenCV's optimised kernels or without.
    """
    from jcmm_viz.recording import cpu_kernels  # what a recording stores of this machine

    available = set(cpu_kernels().split())
    if "AVX512-SKX" in available:
        return "avx512-libm" if numpy_trigonometry_is_libm() else "avx512"
    if "AVX2" in available:
        return "avx2"
    return None


def numpy_trigonometry_is_libm() -> bool:
    """Whether numpy's float64 ``sin`` and ``cos`` give the C library's bits (``math.sin``)
    over a spread of angles, rather than those of numpy's own SIMD kernels."""
    import math

    angles = np.linspace(-20.0, 20.0, 4001)
    return all(
        np.array_equal(np.asarray(ours(angles)), [theirs(a) for a in angles.tolist()])
        for ours, theirs in ((np.sin, math.sin), (np.cos, math.cos))
    )


def pinned(pins: Mapping[str, T]) -> T:
    """The pin of this machine's kind (:func:`simd_kind`); skips the test on a kind that has
    none (its bits were never taken: re-pin there on purpose, as the test's module says)."""
    kind = simd_kind()
    if kind not in pins:
        pytest.skip(
            f"no pinned bits for this machine (OpenCV's kernels: {cv2.getCPUFeaturesLine()}); "
            f"pinned kinds: {', '.join(sorted(pins))}"
        )
    return pins[kind]


#: Image size of the test clips (width, height).
CLIP_SIZE = (64, 48)
#: A right arm in mm, world z up, about 2.5 m in front of the camera.
ARM_JOINTS = ["right_shoulder", "right_elbow", "right_wrist"]
ARM_PARENTS = [None, "right_shoulder", "right_elbow"]
ARM_POSITIONS = [[200.0, 0.0, 1400.0], [260.0, 0.0, 1100.0], [300.0, -200.0, 900.0]]


def clip_camera(image_size: tuple[int, int] = CLIP_SIZE) -> Camera:
    width, height = image_size
    K = np.array([[60.0, 0.0, (width - 1) / 2], [0.0, 60.0, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return Camera.look_at(
        eye=[0.0, -2500.0, 1200.0],
        target=[0.0, 0.0, 1200.0],
        up=[0.0, 0.0, 1.0],
        K=K,
        image_size=image_size,
    )


@dataclass
class ClipFiles:
    """What :func:`make_clip` wrote: the paths and the sidecar dict."""

    video: Path
    sidecar: Path
    data: dict[str, Any]
    camera: Camera

    def write_sidecar(self, data: dict[str, Any] | None = None) -> None:
        if data is not None:
            self.data = data
        self.sidecar.write_text(json.dumps(self.data, indent=1))


def write_video(
    path: Path, frames: int, size: tuple[int, int], draw: Callable[[int], np.ndarray] | None = None
) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, size)
    assert writer.isOpened()
    try:
        for i in range(frames):
            if draw is None:
                image = np.full((size[1], size[0], 3), 40 + 20 * i, np.uint8)
            else:
                image = draw(i)
            writer.write(image)
    finally:
        writer.release()


def two_view_sidecar(
    files: ClipFiles, tmp_path: Path, first: dict | None = None, second: dict | None = None,
    **top: Any,
) -> Path:  # fmt: skip
    """A jcmm-clip/2 sidecar ``two.json`` of two views ``A`` and ``B`` of ``files``' video
    (a :func:`make_clip` clip; ``B`` reads a copy, ``<stem>_B<suffix>``, as two views may not
    share one video), each view's entry updated with ``first`` / ``second`` and the top level
    with ``top``."""
    camera = files.data["camera"]
    copy = files.video.with_name(f"{files.video.stem}_B{files.video.suffix}")
    copy.write_bytes(files.video.read_bytes())
    data = {
        "schema": "jcmm-clip/2",
        "fps": 25.0,
        "units": "mm",
        "views": [
            {"name": "A", "video": files.video.name, "camera": camera, **(first or {})},
            {"name": "B", "video": copy.name, "camera": camera, **(second or {})},
        ],
        "joints": files.data["joints"],
        "parents": files.data["parents"],
        "ground_truth": files.data["ground_truth"],
        **top,
    }
    sidecar = tmp_path / "two.json"
    sidecar.write_text(json.dumps(data))
    return sidecar


@pytest.fixture
def make_clip(tmp_path: Path) -> Callable[..., ClipFiles]:
    """Factory writing ``<name>.avi`` (MJPG) and ``<name>.json`` into ``tmp_path``.

    ``make_clip(frames=5, joints=..., parents=..., positions=..., mutate=fn, **overrides)``:
    the ground truth has one complete entry per frame (the arm drifts 10 mm per frame in x);
    ``overrides`` replace top-level sidecar keys and ``mutate(data)`` may edit the sidecar
    dict in place before it is written.
    """

    def make(
        frames: int = 5,
        *,
        name: str = "clip",
        joints: list[str] | None = None,
        parents: list[str | None] | None = None,
        positions: list[list[float]] | None = None,
        video_size: tuple[int, int] = CLIP_SIZE,
        mutate: Callable[[dict[str, Any]], None] | None = None,
        **overrides: Any,
    ) -> ClipFiles:
        camera = clip_camera()
        joints = ARM_JOINTS if joints is None else joints
        parents = ARM_PARENTS if parents is None else parents
        base = np.array(ARM_POSITIONS if positions is None else positions, dtype=np.float64)
        gt = [(base + [10.0 * f, 0.0, 0.0]).tolist() for f in range(frames)]

        def draw(f: int) -> np.ndarray:
            image = np.full((video_size[1], video_size[0], 3), 90, np.uint8)
            uv, _ = camera.project(np.array(gt[f]))
            for j, p in enumerate(parents):
                if p is not None:
                    a, b = uv[joints.index(p)], uv[j]
                    a, b = (tuple(int(round(v)) for v in x) for x in (a, b))
                    cv2.line(image, a, b, (0, 0, 255), thickness=3)
            return image

        video = tmp_path / f"{name}.avi"
        write_video(video, frames, video_size, draw)
        data: dict[str, Any] = {
            "schema": "jcmm-clip/1",
            "video": video.name,
            "fps": 25.0,
            "units": "mm",
            "camera": {
                "image_size": list(camera.image_size),
                "K": camera.K.tolist(),
                "dist": [0.0, 0.0, 0.0, 0.0, 0.0],
                "R": camera.R.tolist(),
                "t": camera.t.tolist(),
            },
            "joints": list(joints),
            "parents": list(parents),
            "ground_truth": gt,
        }
        data.update(overrides)
        if mutate is not None:
            mutate(data)
        files = ClipFiles(video=video, sidecar=tmp_path / f"{name}.json", data=data, camera=camera)
        files.write_sidecar()
        return files

    return make


@pytest.fixture
def fresh_python() -> Callable[..., subprocess.CompletedProcess]:
    """``fresh_python(code)``: run ``code`` in a new interpreter started in the checkout (so
    it imports this tree's package), capturing its text output."""

    def run(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=Path(__file__).resolve().parents[1],
        )

    return run


#: The dark clip's frames, and the first black one.
DARK_FRAMES = 24
DARK_FROM = 10


@pytest.fixture(scope="session")
def dark_clip(tmp_path_factory) -> Path:
    """A rendered frontal clip (24 frames, seed 2) whose video is rewritten with every frame
    from 10 on black; the sidecar (camera, ground truth) is kept. Returns the video's path."""
    from jcmm_viz.synth import black_out, write_clip

    video, _ = write_clip(
        tmp_path_factory.mktemp("dark"), frames=DARK_FRAMES, seed=2, motion="frontal", name="dark"
    )
    black_out(video, DARK_FROM)
    return video


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    """A miniature HumanEva-I tree (three .cal cameras, .ofs, a C3D, rendered videos with
    junk first frames): :func:`test_humaneva.make_tree`."""
    from test_humaneva import make_tree

    return make_tree(tmp_path_factory.mktemp("humaneva"))
