"""The synthetic scene: where the canonical subject stands, the camera that films it, and the
seeded random sub-streams that vary a scene with its seed.

World Z up, mm. The subject stands at the origin facing the camera (facing -y); the subject's
right is -x, and the right shoulder sits at :data:`SHOULDER`, fixed in space for the whole clip
(the tracker holds the root at its frame-0 position). The camera (:func:`synth_camera`) stands
about 3.5 m away, near (300, -3500, 1300), looking at about (-150, 0, 1150), with fx = fy ~ 1000
px, the principal point near the image centre and a little lens distortion (k1 ~ -0.05,
k2 ~ 0.01, tiny p1, p2), all jittered a little with the seed. :func:`multi_view_cameras` adds
up to seven more around the subject (C1 is that camera), for multi-view clips.

Both the renderer (:mod:`jcmm_viz.synth`) and the placement of motion capture in the scene
(:mod:`jcmm_viz.bvh`) stand on this; it needs neither the renderer nor OpenCV.

Every concern of a scene draws from its own ``np.random.default_rng([seed, stream, ...])``
sub-stream (:func:`substream`), never from the global RNG; the stream ids are listed here, so
that no two concerns share one.
"""

from __future__ import annotations

import numpy as np

from jcmm_viz.camera import Camera

__all__ = [
    "IMAGE_SIZE",
    "SHOULDER",
    "MAX_VIEWS",
    "VIEW_AZIMUTHS_DEG",
    "VIEW_TARGET",
    "synth_camera",
    "multi_view_cameras",
    "check_seed",
    "substream",
]

#: Image size of the synthetic camera (width, height), pixels.
IMAGE_SIZE = (640, 480)

#: The right shoulder of the canonical subject (world mm); the static body is built around it.
SHOULDER = np.array([-180.0, 0.0, 1400.0])
SHOULDER.setflags(write=False)

# Sub-stream ids of np.random.default_rng([seed, stream]).
STREAM_BODY = 1
STREAM_MOTION = 2
STREAM_CAMERA = 3
STREAM_BACKGROUND = 4
STREAM_DRIFT = 5
STREAM_NOISE = 6
STREAM_VIEW_CAMERA = 7  # [seed, 7, view]: the jitter of view ``view`` >= 1 (C2, C3, ...)
STREAM_VIEW_NOISE = 8  # [seed, 8, view, frame]: pixel noise of view ``view`` >= 1
STREAM_BACKDROP = 9  # the backdrop beyond C1's field of view (what C2, C3, ... see)
STREAM_BODY_MOTION = 10  # the rendered subject's own motion (synth's ``body="lunge"``)

#: Nominal eye and target of :func:`synth_camera` (world mm), before the seeded jitter; every
#: view of :func:`multi_view_cameras` looks at (about) the same target, the right arm's region.
_EYE = np.array([300.0, -3500.0, 1300.0])
VIEW_TARGET = np.array([-150.0, 0.0, 1150.0])
VIEW_TARGET.setflags(write=False)
_EYE.setflags(write=False)

#: The most views :func:`multi_view_cameras` places.
MAX_VIEWS = 8
#: Nominal azimuth of view C1, C2, ... (degrees about the vertical through the arm region,
#: from C1, positive toward the subject's left): the views that see the tracked right arm
#: first (its side, behind it, in front of it), then the left half; eight make a ring 45
#: degrees apart. A left camera as C3 sees the right arm behind the torso (measured: 3 views
#: then tracked worse than 2, docs/benchmarks.md).
VIEW_AZIMUTHS_DEG = (0.0, -90.0, -135.0, -45.0, 45.0, 180.0, 90.0, 135.0)


def check_seed(seed: int) -> int:
    """``seed`` as an int; ValueError unless it is a non-negative integer."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def substream(seed: int, *stream: int) -> np.random.Generator:
    """The generator of sub-stream ``stream`` (ids ``STREAM_*``, then any indices) of ``seed``."""
    return np.random.default_rng([check_seed(seed), *stream])


def synth_camera(seed: int = 0) -> Camera:
    """The synthetic camera: 640x480, fx = fy ~ 1000, about 3.5 m in front of the subject."""
    rng = substream(seed, STREAM_CAMERA)
    eye = _EYE + rng.uniform(-1, 1, 3) * [60.0, 100.0, 50.0]
    target = VIEW_TARGET + rng.uniform(-1, 1, 3) * [25.0, 0.0, 25.0]
    return _jittered_camera(rng, eye, target)


def _jittered_camera(rng: np.random.Generator, eye: np.ndarray, target: np.ndarray) -> Camera:
    """Seeded intrinsics (fx ~ 1000, centre and distortion jittered) for a camera at ``eye``."""
    f = 1000.0 + rng.uniform(-25.0, 25.0)
    fy = f * (1.0 + rng.uniform(-0.002, 0.002))
    width, height = IMAGE_SIZE
    cx = (width - 1) / 2 + rng.uniform(-4.0, 4.0)
    cy = (height - 1) / 2 + rng.uniform(-4.0, 4.0)
    K = np.array([[f, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    dist = np.array(
        [
            -0.05 + rng.uniform(-0.01, 0.01),
            0.01 + rng.uniform(-0.004, 0.004),
            rng.uniform(-5e-4, 5e-4),
            rng.uniform(-5e-4, 5e-4),
            0.0,
        ]
    )
    return Camera.look_at(eye, target, [0.0, 0.0, 1.0], K, IMAGE_SIZE, dist)


def multi_view_cameras(seed: int, n: int) -> list[Camera]:
    """The ``n`` calibrated views C1..Cn of the synthetic scene (1 <= n <= :data:`MAX_VIEWS`).

    C1 is :func:`synth_camera` ``(seed)`` itself. View k >= 2 stands at the nominal azimuth
    :data:`VIEW_AZIMUTHS_DEG` ``[k - 1]`` around the vertical through C1's nominal target (the
    right arm's region), +-5 degrees, at C1's nominal distance (3.53 m, +-100 mm) and height
    (1300 mm, +-50 mm), looks at that target (+-25 mm in each axis) and has its own intrinsics
    drawn like C1's; all from the sub-stream ``[seed, STREAM_VIEW_CAMERA, k - 1]``. The list
    for ``n`` is the first ``n`` of the list for :data:`MAX_VIEWS`.
    """
    seed = check_seed(seed)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_VIEWS:
        raise ValueError(f"the number of views must be an integer from 1 to {MAX_VIEWS}, got {n!r}")
    cameras = [synth_camera(seed)]
    rel = _EYE - VIEW_TARGET
    for view in range(1, int(n)):
        rng = substream(seed, STREAM_VIEW_CAMERA, view)
        phi = np.deg2rad(VIEW_AZIMUTHS_DEG[view] + rng.uniform(-5.0, 5.0))
        c, s = np.cos(phi), np.sin(phi)
        horizontal = np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]])
        horizontal *= 1.0 + rng.uniform(-100.0, 100.0) / float(np.linalg.norm(rel))
        eye = VIEW_TARGET + [horizontal[0], horizontal[1], rel[2] + rng.uniform(-50.0, 50.0)]
        target = VIEW_TARGET + rng.uniform(-25.0, 25.0, 3)
        cameras.append(_jittered_camera(rng, eye, target))
    return cameras
