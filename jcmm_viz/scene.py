"""The synthetic scene: where the canonical subject stands, the camera that films it, and the
seeded random sub-streams that vary a scene with its seed.

World Z up, mm. The subject stands at the origin facing the camera (facing -y); the subject's
right is -x, and the right shoulder sits at :data:`SHOULDER`, fixed in space for the whole clip
(the tracker holds the root at its frame-0 position). The camera (:func:`synth_camera`) stands
about 3.5 m away, near (300, -3500, 1300), looking at about (-150, 0, 1150), with fx = fy ~ 1000
px, the principal point near the image centre and a little lens distortion (k1 ~ -0.05,
k2 ~ 0.01, tiny p1, p2), all jittered a little with the seed.

Both the renderer (:mod:`jcmm_viz.synth`) and the placement of motion capture in the scene
(:mod:`jcmm_viz.bvh`) stand on this; it needs neither the renderer nor OpenCV.

Every concern of a scene draws from its own ``np.random.default_rng([seed, stream, ...])``
sub-stream (:func:`substream`), never from the global RNG; the stream ids are listed here, so
that no two concerns share one.
"""

from __future__ import annotations

import numpy as np

from jcmm_viz.camera import Camera

__all__ = ["IMAGE_SIZE", "SHOULDER", "synth_camera", "check_seed", "substream"]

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
    eye = np.array([300.0, -3500.0, 1300.0]) + rng.uniform(-1, 1, 3) * [60.0, 100.0, 50.0]
    target = np.array([-150.0, 0.0, 1150.0]) + rng.uniform(-1, 1, 3) * [25.0, 0.0, 25.0]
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
