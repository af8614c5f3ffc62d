"""Synthetic clip bundles with full ground truth: a rendered right arm seen by a calibrated camera.

A bundle is ``<name>.avi`` (MJPG, 640x480, 25 fps) plus the sidecar ``<name>.json``
(schema ``jcmm-clip/1``: camera, joint names and parents, per-frame 3D ground truth in mm, and
an informational ``synth`` key that readers ignore). The video is written by OpenCV's built-in
MJPEG writer (``cv2.CAP_OPENCV_MJPEG``), which honours ``cv2.VIDEOWRITER_PROP_QUALITY``
(:data:`VIDEO_QUALITY`); the default FFmpeg backend ignores it.

Scene (HumanEva-like scale; world Z up, mm): the subject at the origin facing the camera,
its right shoulder at :data:`~jcmm_viz.scene.SHOULDER`, filmed by
:func:`~jcmm_viz.scene.synth_camera` (re-exported here) from about 3.5 m; both are defined in
:mod:`jcmm_viz.scene`, which the motion-capture reader shares without importing the renderer.

Appearance, chosen so that every tracked joint is observable:

* right upper arm: a short shirt sleeve of saturated blue (:data:`COLOURS` ``"sleeve"``),
  shoulder to elbow, capsule radius 45 mm;
* right forearm: bare skin, elbow to wrist, radius 38 mm;
* right hand: a green glove, radius 40 mm, reaching 90 mm beyond the wrist, so the skin/glove
  boundary marks the wrist and the forearm's far end can be seen (and scored) in the image;
* torso: a purple vest (distinct from sleeve, skin and glove); a skin-coloured head with dark
  hair; a static left arm (blue sleeve, bare forearm and bare hand) and dark trousers;
* background: seeded low-frequency colour blobs plus finer clutter (rectangles, ellipses,
  lines), all of low saturation, so no limb colour appears in it.

Limbs are capsules drawn by projecting sampled 3D surface points with the :class:`Camera`
(distortion included), so the drawing agrees with the calibration. Each capsule is split into
short pieces along its axis and a few bands across its width (simple cylinder shading from a
fixed light); every piece is a flat polygon with its own camera-frame depth and all pieces are
painted far to near (painter's algorithm). The static body is painted once into a base image
with a per-pixel depth map; each frame paints the moving arm and keeps an arm pixel only where
it is nearer than the static body. Per frame, a slow global brightness drift (within +-15%
over the clip), a light optical blur and Gaussian pixel noise of ``noise`` grey levels follow.

Motion: the arm is parametrised by shoulder flexion (forward, toward the camera), shoulder
abduction (sideways, away from the body), humeral rotation (positive = internal, bringing a
bent forearm across the body) and elbow flexion (0 = straight). Each angle is a base plus a
sum of 2-3 seeded sinusoids (frequencies drawn from 0.15-0.6 Hz, 0.35-0.6 Hz for ``fast``)
whose amplitudes keep it inside its anatomical range (elbow [10, 130] deg, flexion [-10, 80],
abduction [5, 80], rotation [-90, 70]). Time is then rescaled (angles evaluated at
``t / time_stretch``) so the clip's peak wrist speed (finite differences x fps) meets the
preset's target, 1.35 m/s (``fast``: 1.5 m/s), and never exceeds it: a faster motion is slowed
down; a slower one is sped up, but at most 2x, so a few seeds peak lower (down to ~0.8 m/s).
Trajectories whose elbow, wrist or hand leave the image (40 px margin) or whose forearm or
hand run into the body are damped (amplitudes x 0.85) and retried.
Presets (:data:`MOTIONS`): ``mixed`` (all components), ``depth`` (mostly toward and away from
the camera), ``across`` (mostly in the image plane), ``fast`` (smaller, quicker components at
1.5 m/s peak), ``frontal`` (the arm held out to the side, less elbow flexion, and every frame checked for
self-occlusion and a limb pointing at the camera: the paper's setting, "made in the front to
reduce the self-occlusions"; the wrist still moves 250-300 mm towards and away from the
camera).

Multi-view clips (``write_clip(..., views=N)``, N up to :data:`MAX_VIEWS`): the same motion
filmed by the N cameras of :func:`multi_view_cameras` (C1 is :func:`synth_camera`; C2 at the
subject's right, C3 behind on the right, C4 in front on the right, then C5 front-left, C6
behind, C7 left and C8 behind-left, :data:`~jcmm_viz.scene.VIEW_AZIMUTHS_DEG`; all at C1's
distance and height, looking at the arm), written as ``<name>_C1.avi`` .. ``<name>_CN.avi`` and one
``jcmm-clip/2`` sidecar (:func:`multi_view_sidecar_dict`). Every view renders the same 3D
scene through its own camera (its own visible surfaces, depth order and occlusion, under the
one fixed light and brightness drift) over one backdrop at infinity: C1's background image
over C1's field of view and a seeded panorama with the same texture elsewhere
(:func:`_view_background`); each view has its own pixel noise. C1's video is byte for byte the
one-view clip's. The motion is chosen for C1 (frame 0 clear, ``frontal``'s checks); the other
views are only checked to keep every joint and the hand in the image (:func:`check_views`):
they may see the arm foreshortened or hidden behind the body.

Everything is deterministic for a seed: each concern draws from its own
``np.random.default_rng([seed, stream])`` sub-stream (:func:`jcmm_viz.scene.substream`; frame
``i``'s noise from ``[seed, stream, i]``, view k >= 1's from ``[seed, stream, k, i]``), never
from the global RNG.
"""

from __future__ import annotations

import functools
import json
import math
import os
import statistics
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from jcmm_viz.camera import Camera
from jcmm_viz.scene import (
    MAX_VIEWS,
    SHOULDER,
    STREAM_BACKDROP,
    STREAM_BACKGROUND,
    STREAM_BODY,
    STREAM_BODY_MOTION,
    STREAM_DRIFT,
    STREAM_MOTION,
    STREAM_NOISE,
    STREAM_VIEW_NOISE,
    VIEW_TARGET,
    check_seed,
    multi_view_cameras,
    substream,
    synth_camera,
)

__all__ = [
    "black_out",
    "JOINTS",
    "PARENTS",
    "MOTIONS",
    "COLOURS",
    "SCHEMA",
    "arm_trajectory",
    "BODY_MOTIONS",
    "body_offsets",
    "MULTI_VIEW_SCHEMA",
    "MAX_VIEWS",
    "synth_camera",
    "multi_view_cameras",
    "check_views",
    "render_frames",
    "render_views",
    "write_clip",
    "sidecar_dict",
    "multi_view_sidecar_dict",
    "view_name",
    "view_video_name",
]

SCHEMA = "jcmm-clip/1"
#: The schema of a multi-view clip (:func:`write_clip` with ``views`` > 1).
MULTI_VIEW_SCHEMA = "jcmm-clip/2"
SYNTH_VERSION = 1
JOINTS = ("right_shoulder", "right_elbow", "right_wrist")
PARENTS = (None, "right_shoulder", "right_elbow")
#: MJPG quality (cv2.VIDEOWRITER_PROP_QUALITY, 0-100) of OpenCV's built-in MJPEG writer. Its
#: scale is not libjpeg's: 80 gives ~7 MB per 100 noisy frames; 22 gives ~2.8 MB at ~38 dB
#: PSNR, about what libjpeg reaches at quality 70 (the FFmpeg backend ignores this property).
VIDEO_QUALITY = 22

#: Capsule radii (mm) of the right arm and the glove's reach beyond the wrist.
UPPER_ARM_RADIUS = 45.0
FOREARM_RADIUS = 38.0
HAND_RADIUS = 40.0
HAND_LENGTH = 90.0

#: BGR base colours (before shading, drift and noise).
COLOURS: dict[str, tuple[int, int, int]] = {
    "sleeve": (200, 80, 20),  # saturated blue, hue ~108 (OpenCV 0-180)
    "skin": (105, 145, 205),  # hue ~12, saturation ~125
    "glove": (40, 185, 45),  # saturated green, hue ~61
    "vest": (150, 40, 120),  # purple, hue ~142
    "trousers": (62, 56, 52),
    "hair": (30, 36, 48),
}

# World directions of the subject (facing -y, right is -x).
_DOWN = np.array([0.0, 0.0, -1.0])
_FORWARD = np.array([0.0, -1.0, 0.0])
_LATERAL = np.array([-1.0, 0.0, 0.0])  # away from the body on the right side

#: How the rendered subject's body moves (``write_clip(body=...)``). ``still``: it stands, the
#: shoulder fixed (the paper's clips, and every clip before this option). ``lunge``: the whole
#: body steps sideways and back, towards and away from the camera, and dips as it goes out
#: (:func:`body_offsets`), the arm moving on it as before, so the chain's root moves as a real
#: subject's does. ``mocap``: a motion-capture trajectory's own shoulder motion (``synth --bvh
#: FILE --body mocap``), the body following it.
BODY_MOTIONS = ("still", "lunge", "mocap")
#: The lunge's sideways and depth amplitudes and its dip (mm): the body goes up to twice the
#: amplitude from its frame-0 place (sinusoids that start at 0), so up to 500 mm sideways.
LUNGE_SIDE_MM = 250.0
LUNGE_DEPTH_MM = 100.0
LUNGE_DIP_MM = 100.0

#: Anatomical limits (degrees) of (flexion, abduction, rotation, elbow flexion).
ANGLE_LIMITS = ((-10.0, 80.0), (5.0, 80.0), (-90.0, 70.0), (10.0, 130.0))


@dataclass(frozen=True)
class _Motion:
    """A preset: per angle (centre, amplitude) in degrees, frequency range, target peak."""

    angles: tuple[tuple[float, float], ...]
    freq: tuple[float, float]
    peak_speed: float  # m/s
    #: Every frame like frame 0 (no self-occlusion, no limb pointing at the camera).
    frontal: bool = False


#: Motion presets (angles: flexion, abduction, rotation, elbow flexion).
MOTIONS: dict[str, _Motion] = {
    "mixed": _Motion(((35.0, 30.0), (30.0, 22.0), (0.0, 30.0), (70.0, 50.0)), (0.15, 0.6), 1.35),
    "depth": _Motion(((38.0, 36.0), (15.0, 6.0), (-5.0, 10.0), (70.0, 55.0)), (0.15, 0.6), 1.35),
    "across": _Motion(((8.0, 6.0), (40.0, 30.0), (-75.0, 12.0), (65.0, 45.0)), (0.15, 0.6), 1.35),
    "fast": _Motion(((35.0, 24.0), (30.0, 18.0), (0.0, 24.0), (70.0, 40.0)), (0.35, 0.6), 1.5),
    "frontal": _Motion(
        ((35.0, 30.0), (45.0, 20.0), (-30.0, 25.0), (50.0, 35.0)), (0.15, 0.6), 1.35, frontal=True
    ),
}
#: The largest allowed speed-up of the time axis when a motion is slower than its target.
_MAX_SPEEDUP = 2.0
#: Candidate start times (s of motion time) tried until frame 0 shows both limbs clearly.
_START_STEP = 0.35
_START_TRIES = 30
_IMAGE_MARGIN = 40.0
#: Static parts the moving forearm and hand must not run into.
_SOLID_PARTS = ("torso_r", "torso_c", "torso_l", "hips", "neck", "head", "left_upper", "left_fore")


# --------------------------------------------------------------------------------------------
# Motion


def _arm_from_angles(angles: np.ndarray, lengths: tuple[float, float]) -> np.ndarray:
    """``(F, 4)`` degrees (flexion, abduction, rotation, elbow) -> ``(F, 3, 3)`` joints in mm."""
    f, a, r, e = np.deg2rad(angles).T
    D, Fw, L = _DOWN, _FORWARD, _LATERAL
    # Abduction rotates about the forward axis (down -> lateral), then flexion about the
    # lateral axis (down -> forward). The same rotation carries the local frame.
    cf, sf, ca, sa = np.cos(f), np.sin(f), np.cos(a), np.sin(a)
    d = (ca * cf)[:, None] * D + (ca * sf)[:, None] * Fw + sa[:, None] * L
    p0 = cf[:, None] * Fw - sf[:, None] * D  # forward, carried by the flexion
    lat = ca[:, None] * L - (sa * cf)[:, None] * D - (sa * sf)[:, None] * Fw
    medial = -lat
    p = np.cos(r)[:, None] * p0 + np.sin(r)[:, None] * medial  # humeral rotation about d
    fore = np.cos(e)[:, None] * d + np.sin(e)[:, None] * p
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    fore /= np.linalg.norm(fore, axis=1, keepdims=True)
    shoulder = np.broadcast_to(SHOULDER, d.shape)
    elbow = shoulder + lengths[0] * d
    wrist = elbow + lengths[1] * fore
    return np.stack([shoulder, elbow, wrist], axis=1)


def _sinusoids(rng: np.random.Generator, motion: _Motion) -> list[np.ndarray]:
    """Per angle a ``(k, 3)`` array of (amplitude deg, frequency Hz, phase rad), k in {2, 3}."""
    comps = []
    lo_f, hi_f = motion.freq
    for (centre, amp), (lo, hi) in zip(motion.angles, ANGLE_LIMITS, strict=True):
        assert lo <= centre - amp and centre + amp <= hi, "preset leaves the anatomical range"
        k = int(rng.integers(2, 4))
        # One frequency per stratum so the components differ.
        edges = np.linspace(lo_f, hi_f, k + 1)
        freqs = rng.uniform(edges[:-1], edges[1:])
        weights = rng.uniform(0.5, 1.0, k)
        amps = amp * weights / weights.sum()
        phases = rng.uniform(0.0, 2 * np.pi, k)
        comps.append(np.stack([amps, rng.permutation(freqs), phases], axis=1))
    return comps


def _angles(comps: list[np.ndarray], motion: _Motion, t: np.ndarray, gain: float) -> np.ndarray:
    out = np.empty((t.size, len(comps)))
    for i, (c, (centre, _)) in enumerate(zip(comps, motion.angles, strict=True)):
        amps, freqs, phases = c.T
        out[:, i] = centre + gain * (amps * np.sin(2 * np.pi * freqs * t[:, None] + phases)).sum(
            axis=1
        )
    return out


def _peak_speed(joints: np.ndarray, fps: float) -> float:
    """Peak wrist speed in m/s (finite differences x fps)."""
    if joints.shape[0] < 2:
        return 0.0
    v = np.linalg.norm(np.diff(joints[:, 2], axis=0), axis=1) * fps / 1000.0
    return float(v.max())


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    denom = float(ab @ ab)
    s = np.zeros(points.shape[:-1]) if denom == 0 else np.clip((points - a) @ ab / denom, 0, 1)
    return np.linalg.norm(points - (a + s[..., None] * ab), axis=-1)


def _frontal_ok(joints: np.ndarray, camera: Camera) -> bool:
    """Every frame as readable as frame 0 must be: no limb foreshortened under 40% of its
    length, and the forearm and hand never over the upper arm in the image."""
    s, e, w = joints[:, 0], joints[:, 1], joints[:, 2]
    f = float(camera.K[0, 0])
    cam = camera.world_to_camera(joints)
    uv, _ = camera.project(joints)
    for a, b in ((0, 1), (1, 2)):
        full = np.linalg.norm(joints[:, b] - joints[:, a], axis=1) * f
        full = full / (0.5 * (cam[:, a, 2] + cam[:, b, 2]))
        if np.any(np.linalg.norm(uv[:, b] - uv[:, a], axis=1) < 0.4 * full):
            return False
    fore = (w - e) / np.linalg.norm(w - e, axis=1, keepdims=True)
    tip = w + HAND_LENGTH * fore
    k = np.linspace(0.0, 1.0, 12)[None, :, None]
    upper = s[:, None] + k * 0.65 * (e - s)[:, None]
    start = e + 0.35 * (w - e)
    lower = start[:, None] + k * (tip - start)[:, None]
    uv_u, _ = camera.project(upper)
    uv_l, _ = camera.project(lower)
    gap = np.linalg.norm(uv_u[:, :, None] - uv_l[:, None], axis=-1).min(axis=(1, 2))
    need = (UPPER_ARM_RADIUS + HAND_RADIUS) * f / cam[:, 1, 2] + 3.0
    return bool(np.all(gap >= need))


def _pose_ok(joints: np.ndarray, camera: Camera, frontal: bool = False) -> bool:
    """Elbow, wrist and hand tip in the image (with margin); forearm and hand clear the body;
    with ``frontal``, also :func:`_frontal_ok`."""
    if frontal and not _frontal_ok(joints, camera):
        return False
    elbow, wrist = joints[:, 1], joints[:, 2]
    fore = wrist - elbow
    fore = fore / np.linalg.norm(fore, axis=1, keepdims=True)
    tip = wrist + HAND_LENGTH * fore
    pts = np.stack([elbow, wrist, tip], axis=1)
    cam = camera.world_to_camera(pts)
    if np.any(cam[..., 2] < 500.0):
        return False
    uv, _ = camera.project(pts)
    if not np.all(camera.in_image(uv, margin=_IMAGE_MARGIN)):
        return False
    # Samples from the elbow to the hand tip against the torso, hips, neck, head, left arm.
    s = np.linspace(0.0, 1.0, 8)
    samples = elbow[:, None] + s[None, :, None] * (tip - elbow)[:, None]  # (F, 8, 3)
    radius = np.where(s < 0.7, FOREARM_RADIUS, HAND_RADIUS)
    for part in _body_parts(joints[0, 0]):
        if part.name in _SOLID_PARTS:
            dist = _segment_distance(samples, part.a, part.b)
            if np.any(dist < part.radius + radius - 10.0):
                return False
    return True


def _bone_lengths(seed: int) -> tuple[float, float]:
    rng = substream(seed, STREAM_BODY)
    return 290.0 + float(rng.uniform(-12.0, 12.0)), 270.0 + float(rng.uniform(-12.0, 12.0))


def _fit_time(
    comps: list[np.ndarray],
    preset: _Motion,
    t0: np.ndarray,
    gain: float,
    lengths: tuple[float, float],
    fps: float,
    start: float = 0.0,
) -> tuple[np.ndarray, float, float]:
    """Rescale time so the clip's peak wrist speed meets the preset's target.

    The angles are evaluated at ``start + t0 / stretch``: ``stretch > 1`` slows the motion down,
    ``stretch < 1`` (at most :data:`_MAX_SPEEDUP` times faster) speeds up a motion that is
    slower than the target. The peak is re-measured after each step (it depends on which
    part of the motion the clip window sees) and never ends above the target.
    Returns ``(joints, stretch, peak m/s)``.
    """
    target = preset.peak_speed
    stretch = 1.0
    joints = _arm_from_angles(_angles(comps, preset, start + t0, gain), lengths)
    peak = _peak_speed(joints, fps)
    for step in range(60):
        if peak <= 0.0:
            break
        ratio = peak / target
        if ratio <= 1.0 and (ratio > 0.995 or stretch <= 1.0 / _MAX_SPEEDUP):
            break
        # Overshoot a little after many steps so the loop cannot hover just above the target.
        stretch = max(stretch * ratio * (1.0 + 1e-3 * (step >= 20)), 1.0 / _MAX_SPEEDUP)
        joints = _arm_from_angles(_angles(comps, preset, start + t0 / stretch, gain), lengths)
        peak = _peak_speed(joints, fps)
    if peak > target:  # pragma: no cover - the loop converges long before
        raise RuntimeError("could not bring the wrist speed under the target")
    return joints, stretch, peak


def _first_frame_clear(joints: np.ndarray, camera: Camera) -> bool:
    """Frame 0 shows both limbs: neither points at the camera, the forearm and hand do not
    cover the upper arm in the image, and no static body part hides either limb's middle or
    the wrist. (Trackers take their appearance models from frame 0.)"""
    s, e, w = joints
    fore = (w - e) / np.linalg.norm(w - e)
    tip = w + HAND_LENGTH * fore
    f = float(camera.K[0, 0])
    cam = camera.world_to_camera(np.stack([s, e, w]))
    eye = camera.centre_world

    def px(mm: float, depth: float) -> float:
        return mm * f / depth

    uv, _ = camera.project(np.stack([s, e, w]))
    for (a, b), (za, zb) in (((0, 1), (cam[0, 2], cam[1, 2])), ((1, 2), (cam[1, 2], cam[2, 2]))):
        full = px(float(np.linalg.norm(joints[b] - joints[a])), 0.5 * (za + zb))
        if np.linalg.norm(uv[b] - uv[a]) < 0.6 * full:
            return False
    k = np.linspace(0.0, 1.0, 16)[:, None]
    upper = s + k * 0.65 * (e - s)
    lower = e + 0.35 * (w - e) + k * (tip - e - 0.35 * (w - e))
    uv_u, _ = camera.project(upper)
    uv_l, _ = camera.project(lower)
    gap = np.linalg.norm(uv_u[:, None] - uv_l[None], axis=-1).min()
    if gap < px(UPPER_ARM_RADIUS + HAND_RADIUS, float(cam[1, 2])) + 3.0:
        return False
    steps = np.linspace(60.0, 900.0, 43)[:, None]
    for point in ((s + e) / 2, (e + w) / 2, w):
        ray = (eye - point) / np.linalg.norm(eye - point)
        line = point + steps * ray
        for part in _body_parts(s):
            if part.name in _SOLID_PARTS or part.name == "girdle":
                if np.any(_segment_distance(line, part.a, part.b) < part.radius):
                    return False
    return True


def _trajectory_info(frames: int, seed: int, motion: str, fps: float) -> tuple[np.ndarray, dict]:
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
        raise ValueError(f"frames must be a positive integer, got {frames!r}")
    if motion not in MOTIONS:
        raise ValueError(f"unknown motion {motion!r}; choose from {', '.join(MOTIONS)}")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")
    preset = MOTIONS[motion]
    lengths = _bone_lengths(seed)
    comps = _sinusoids(substream(seed, STREAM_MOTION), preset)
    camera = synth_camera(seed)
    t0 = np.arange(frames) / fps
    gain = 1.0
    for _ in range(40):
        fallback = None
        for k in range(_START_TRIES):
            start = _START_STEP * k
            joints, stretch, peak = _fit_time(comps, preset, t0, gain, lengths, fps, start)
            if not _pose_ok(joints, camera, preset.frontal):
                continue
            if fallback is None:
                fallback = (joints, stretch, peak, start)
            if _first_frame_clear(joints[0], camera):
                break
        else:
            if fallback is None:
                gain *= 0.85
                continue
            joints, stretch, peak, start = fallback
        break
    else:  # pragma: no cover - the preset centres are valid poses
        raise RuntimeError("could not find a valid arm motion")
    names = ("flexion", "abduction", "rotation", "elbow_flexion")
    info = {
        "bone_lengths_mm": [lengths[0], lengths[1]],
        "start_s": start,
        "time_stretch": stretch,
        "amplitude_gain": gain,
        "peak_wrist_speed_m_s": peak,
        "angles_deg": {
            name: {"base": centre, "components": (c * [gain, 1.0, 1.0]).tolist()}
            for name, (centre, _), c in zip(names, preset.angles, comps, strict=True)
        },
    }
    return joints, info


def arm_trajectory(
    frames: int, *, seed: int = 0, motion: str = "mixed", fps: float = 25.0
) -> np.ndarray:
    """The synthetic right-arm motion: ``(frames, 3, 3)`` shoulder, elbow, wrist in world mm.

    Pure and deterministic. The shoulder is fixed, both bone lengths are constant, and the
    peak wrist speed is the preset's target (1.35 m/s; 1.5 m/s for ``fast``), never above
    1.5 m/s.
    """
    return _trajectory_info(frames, seed, motion, fps)[0]


def body_offsets(
    frames: int, *, seed: int = 0, fps: float = 25.0, scale: float = 1.0
) -> np.ndarray:
    """The lunge of ``body="lunge"``: ``(frames, 3)`` world mm by which the whole body (the
    arm's joints with it) is moved from its frame-0 place at each frame; row 0 is zero.

    Sideways (world x, across C1's image and along the rays of the side views) by
    ``LUNGE_SIDE_MM * scale * (sin(2 pi f t + p) - sin p)``, at 0.30-0.45 Hz; towards and away
    from C1 (y) the same at 0.20-0.35 Hz with ``LUNGE_DEPTH_MM``; and down by ``LUNGE_DIP_MM *
    scale`` times the square of the sideways excursion's share of its most, as a lunge bends
    the knees when it goes out. Frequencies and phases from the seed's own sub-stream. The
    peak speed is about 0.7 m/s at ``scale`` 1 (the real footage's shoulder: about 0.75 m/s).
    """
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
        raise ValueError(f"frames must be a positive integer, got {frames!r}")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")
    rng = substream(check_seed(seed), STREAM_BODY_MOTION)
    f_side, f_depth = rng.uniform(0.30, 0.45), rng.uniform(0.20, 0.35)
    p_side, p_depth = rng.uniform(0.0, 2.0 * np.pi, size=2)
    t = np.arange(frames) / fps
    side = np.sin(2.0 * np.pi * f_side * t + p_side) - np.sin(p_side)
    depth = np.sin(2.0 * np.pi * f_depth * t + p_depth) - np.sin(p_depth)
    out = np.zeros((frames, 3))
    out[:, 0] = -LUNGE_SIDE_MM * scale * side  # positive side: out to the subject's right
    out[:, 1] = LUNGE_DEPTH_MM * scale * depth
    out[:, 2] = -LUNGE_DIP_MM * scale * (side / 2.0) ** 2
    return out


def _lunging(
    traj: np.ndarray, cameras: list[Camera], seed: int, fps: float
) -> tuple[np.ndarray, dict]:
    """``traj`` with :func:`body_offsets` added, damped (x 0.85 a try) until every joint and
    the hand stay in every camera's image (:func:`check_views`); the synth block's ``body``."""
    scale = 1.0
    for _ in range(30):
        moved = traj + body_offsets(traj.shape[0], seed=seed, fps=fps, scale=scale)[:, None]
        try:
            check_views(moved, cameras)
        except ValueError:
            scale *= 0.85
            continue
        shoulder = moved[:, 0]
        reach = np.linalg.norm(shoulder - shoulder[0], axis=1)
        speed = np.linalg.norm(np.diff(shoulder, axis=0), axis=1) * fps / 1000.0
        return moved, {
            "motion": "lunge",
            "scale": round(scale, 6),
            "shoulder_reach_mm": round(float(reach.max()), 1),
            "peak_shoulder_speed_m_s": round(float(speed.max()) if speed.size else 0.0, 4),
        }
    raise ValueError("the lunge leaves the view at every amplitude tried; use another seed")


# --------------------------------------------------------------------------------------------
# Rendering


@dataclass(frozen=True)
class _Part:
    name: str
    a: np.ndarray
    b: np.ndarray
    radius: float
    colour: tuple[int, int, int]
    cap_a: bool = True
    cap_b: bool = True


def _body_parts(shoulder: np.ndarray) -> list[_Part]:
    """The static body, placed so the right shoulder is at ``shoulder``."""
    o = np.asarray(shoulder, dtype=np.float64) - SHOULDER
    c = COLOURS

    def part(name, a, b, radius, colour, cap_a=True, cap_b=True):
        return _Part(name, np.add(a, o), np.add(b, o), radius, colour, cap_a, cap_b)

    lw = np.array([215.0, -95.0, 880.0])  # left wrist
    le = np.array([205.0, -20.0, 1120.0])  # left elbow
    fore = (lw - le) / np.linalg.norm(lw - le)
    return [
        part("torso_r", [-55.0, 0.0, 1020.0], [-55.0, 0.0, 1290.0], 105.0, c["vest"]),
        part("torso_l", [55.0, 0.0, 1020.0], [55.0, 0.0, 1290.0], 105.0, c["vest"]),
        part("torso_c", [0.0, 0.0, 1030.0], [0.0, 0.0, 1280.0], 106.0, c["vest"]),
        part("girdle", [-135.0, 0.0, 1385.0], [135.0, 0.0, 1385.0], 60.0, c["vest"]),
        part("hips", [-95.0, 0.0, 965.0], [95.0, 0.0, 965.0], 95.0, c["trousers"]),
        part("thigh_r", [-95.0, 0.0, 930.0], [-100.0, -10.0, 500.0], 75.0, c["trousers"]),
        part("thigh_l", [95.0, 0.0, 930.0], [100.0, -10.0, 500.0], 75.0, c["trousers"]),
        part("shin_r", [-100.0, -10.0, 500.0], [-105.0, 10.0, 90.0], 55.0, c["trousers"]),
        part("shin_l", [100.0, -10.0, 500.0], [105.0, 10.0, 90.0], 55.0, c["trousers"]),
        part("neck", [0.0, 5.0, 1430.0], [0.0, 5.0, 1530.0], 50.0, c["skin"]),
        part("hair", [0.0, 30.0, 1640.0], [0.0, 30.0, 1640.0], 100.0, c["hair"]),
        part("head", [0.0, 0.0, 1615.0], [0.0, 0.0, 1615.0], 100.0, c["skin"]),
        part("left_upper", [180.0, 0.0, 1400.0], le, UPPER_ARM_RADIUS, c["sleeve"]),
        part("left_fore", le, lw, FOREARM_RADIUS, c["skin"], cap_b=False),
        part("left_hand", lw, lw + 50.0 * fore, HAND_RADIUS, c["skin"], cap_a=False),
    ]


def _arm_parts(joints: np.ndarray) -> list[_Part]:
    """The moving right arm for one frame's ``(3, 3)`` joints."""
    s, e, w = joints
    fore = w - e
    n = np.linalg.norm(fore)
    fore = fore / n if n > 0 else _DOWN
    tip = w + (HAND_LENGTH - HAND_RADIUS) * fore
    c = COLOURS
    return [
        _Part("upper_arm", s, e, UPPER_ARM_RADIUS, c["sleeve"]),
        _Part("forearm", e, w, FOREARM_RADIUS, c["skin"], cap_b=False),
        _Part("hand", w, tip, HAND_RADIUS, c["glove"], cap_a=False),
    ]


#: The light (world direction toward it): from the front, above, and the subject's left.
_LIGHT = np.array([0.35, -1.0, 0.55]) / np.linalg.norm([0.35, -1.0, 0.55])
_AMBIENT = 0.42


@dataclass
class _Polys:
    """Flat quads: world vertices ``(P, 4, 3)``, shade ``(P,)``, colour ``(P, 3)``."""

    verts: np.ndarray
    shade: np.ndarray
    colour: np.ndarray


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perp_basis(axis: np.ndarray, view: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``w`` across the axis and the view; ``n`` perpendicular to the axis, toward the viewer.

    ``axis`` is one unit vector, ``view`` ``(..., 3)`` (need not be unit).
    """
    w = np.cross(axis, view)
    norm = np.linalg.norm(w, axis=-1, keepdims=True)
    fallback = np.cross(axis, [0.0, 0.0, 1.0])
    if np.linalg.norm(fallback) < 1e-6:
        fallback = np.cross(axis, [1.0, 0.0, 0.0])
    fallback = fallback / np.linalg.norm(fallback)
    w = np.where(norm > 1e-9, w / np.maximum(norm, 1e-12), fallback)
    n = np.cross(w, axis)
    flip = np.sum(n * view, axis=-1, keepdims=True) < 0
    return w, np.where(flip, -n, n)


def _grid_quads(surf: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A ``(M, N, 3)`` grid of surface points -> ``(Q, 4, 3)`` quads and ``(Q, 3)`` normals."""
    quad = np.stack([surf[:-1, :-1], surf[1:, :-1], surf[1:, 1:], surf[:-1, 1:]], axis=2)
    qn = normals[:-1, :-1] + normals[1:, :-1] + normals[1:, 1:] + normals[:-1, 1:]
    return quad.reshape(-1, 4, 3), _unit(qn.reshape(-1, 3))


def _tessellate(part: _Part, eye: np.ndarray, piece_mm: float, bands: int, rings: int) -> _Polys:
    """Split a capsule's visible surface into flat quads: cylinder pieces x bands, and a
    hemisphere (facing the camera) at each capped end."""
    r = part.radius
    axis = part.b - part.a
    length = float(np.linalg.norm(axis))
    verts, normals = [], []
    if length > 1e-6:
        axis = axis / length
        m = max(1, int(math.ceil(length / piece_mm)))
        P = part.a + np.linspace(0.0, 1.0, m + 1)[:, None] * (part.b - part.a)  # (m+1, 3)
        w, n = _perp_basis(axis, eye - P)
        theta = np.linspace(-np.pi / 2, np.pi / 2, bands + 1)
        nrm = np.sin(theta)[None, :, None] * w[:, None] + np.cos(theta)[None, :, None] * n[:, None]
        q, qn = _grid_quads(P[:, None] + r * nrm, nrm)
        verts.append(q)
        normals.append(qn)
        caps = [e for e, on in ((part.a, part.cap_a), (part.b, part.cap_b)) if on]
    else:
        axis = np.array([0.0, 0.0, 1.0])
        caps = [part.a]
    sectors = 12
    phi = np.linspace(0.0, 2 * np.pi, sectors + 1)
    alpha = np.linspace(0.0, np.pi / 2, rings + 1)  # 0 faces the camera, pi/2 the silhouette
    for centre in caps:
        u = _unit(eye - centre)
        e1, e2 = _perp_basis(u, axis if abs(u @ axis) < 0.99 else np.array([0.0, 0.0, 1.0]))
        ring = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2  # (S+1, 3)
        nrm = np.cos(alpha)[:, None, None] * u + np.sin(alpha)[:, None, None] * ring[None]
        q, qn = _grid_quads(centre + r * nrm, nrm)
        verts.append(q)
        normals.append(qn)
    V = np.concatenate(verts, axis=0)
    N = np.concatenate(normals, axis=0)
    shade = _AMBIENT + (1.0 - _AMBIENT) * np.clip(N @ _LIGHT, 0.0, None)
    colour = np.broadcast_to(np.asarray(part.colour, dtype=np.float64), (V.shape[0], 3))
    return _Polys(V, shade, colour)


def _polys(parts: list[_Part], eye: np.ndarray, piece_mm: float, bands: int, rings: int) -> _Polys:
    items = [_tessellate(p, eye, piece_mm, bands, rings) for p in parts]
    return _Polys(
        np.concatenate([p.verts for p in items]),
        np.concatenate([p.shade for p in items]),
        np.concatenate([p.colour for p in items]),
    )


#: Tessellation (piece length mm, bands across, cap rings): fine for the static body (painted
#: once per clip), coarser for the moving arm (painted every frame).
_STATIC_DETAIL = (12.0, 16, 10)
_ARM_DETAIL = (15.0, 10, 6)
_SHIFT = 4  # sub-pixel bits for cv2 polygon filling
_MAX_PX = 30000.0


def _paint(polys: _Polys, camera: Camera, image: np.ndarray, depth: np.ndarray) -> None:
    """Paint flat polygons far to near into ``image`` (BGR uint8) and ``depth`` (float32)."""
    cam = camera.world_to_camera(polys.verts)
    z = cam[..., 2].mean(axis=1)
    uv, in_front = camera.project(polys.verts)
    ok = in_front.all(axis=1) & np.isfinite(uv).all(axis=(1, 2))
    ok &= (np.abs(uv) < _MAX_PX).all(axis=(1, 2))
    order = np.argsort(-z, kind="stable")
    order = order[ok[order]]
    pts = np.rint((uv - 0.0) * (1 << _SHIFT)).astype(np.int32)
    colours = np.clip(polys.colour * polys.shade[:, None], 0, 255)
    for i in order:
        p = pts[i]
        col = colours[i]
        cv2.fillConvexPoly(
            image, p, (float(col[0]), float(col[1]), float(col[2])), cv2.LINE_8, _SHIFT
        )
        cv2.fillConvexPoly(depth, p, (float(z[i]),), cv2.LINE_8, _SHIFT)


def _background(seed: int, size: tuple[int, int]) -> np.ndarray:
    """C1's backdrop: a textured, low-saturation image (colour blobs plus finer clutter)."""
    return _texture(substream(seed, STREAM_BACKGROUND), size, (6, 8), (15, 20), 160)


def _texture(
    rng: np.random.Generator,
    size: tuple[int, int],
    coarse_grid: tuple[int, int],
    medium_grid: tuple[int, int],
    clutter: int,
) -> np.ndarray:
    """Low-saturation colour blobs (a coarse and a medium ``(rows, cols)`` grid of colours,
    cubic-interpolated) plus ``clutter`` rectangles, ellipses and lines, lightly blurred."""
    width, height = size

    def muted(n: int) -> np.ndarray:
        hsv = np.stack(
            [
                rng.uniform(0, 180, n),
                rng.uniform(8, 45, n),
                rng.uniform(70, 200, n),
            ],
            axis=1,
        )
        hsv = np.clip(np.rint(hsv), 0, [179, 255, 255]).astype(np.uint8)
        return cv2.cvtColor(hsv[None], cv2.COLOR_HSV2BGR)[0].astype(np.float64)

    coarse = muted(coarse_grid[0] * coarse_grid[1]).reshape(*coarse_grid, 3).astype(np.float32)
    img = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    medium = muted(medium_grid[0] * medium_grid[1]).reshape(*medium_grid, 3).astype(np.float32)
    medium = cv2.resize(medium, (width, height), interpolation=cv2.INTER_CUBIC)
    img = 0.75 * img + 0.25 * medium
    img = np.clip(img, 0, 255).astype(np.uint8)
    cols = muted(clutter)
    for k in range(clutter):
        col = tuple(float(v) for v in cols[k])
        kind = rng.integers(0, 3)
        x, y = (int(v) for v in rng.integers(0, [width, height]))
        if kind == 0:
            w, h = (int(v) for v in rng.integers(4, 40, 2))
            cv2.rectangle(img, (x, y), (x + w, y + h), col, -1)
        elif kind == 1:
            ax = (int(rng.integers(3, 25)), int(rng.integers(3, 25)))
            cv2.ellipse(img, (x, y), ax, float(rng.uniform(0, 180)), 0, 360, col, -1)
        else:
            x2, y2 = x + int(rng.integers(-60, 61)), y + int(rng.integers(-60, 61))
            cv2.line(img, (x, y), (x2, y2), col, int(rng.integers(1, 4)), cv2.LINE_AA)
    return cv2.GaussianBlur(img, (3, 3), 0.8)


#: The backdrop beyond C1's view: a panorama on a vertical cylinder at infinity, this many
#: pixels per radian (about the cameras' focal length, so its texture has C1's scale) and
#: this many pixels high (+-22 degrees of elevation around the horizon).
_BACKDROP_PX_PER_RAD = 1000.0
_BACKDROP_HEIGHT = 800


def _backdrop(seed: int) -> np.ndarray:
    """The panorama around the scene (360 degrees of azimuth), textured like C1's backdrop:
    the same blob and clutter sizes and density, from its own sub-stream."""
    width = int(round(2 * np.pi * _BACKDROP_PX_PER_RAD))
    height = _BACKDROP_HEIGHT
    area = width * height / (640 * 480)
    grid = (round(6 * height / 480), round(8 * width / 640))
    fine = (round(15 * height / 480), round(20 * width / 640))
    return _texture(
        substream(seed, STREAM_BACKDROP), (width, height), grid, fine, round(160 * area)
    )


def _undistort(camera: Camera, uv: np.ndarray) -> np.ndarray:
    """``(P, 2)`` pixels -> the undistorted normalised coordinates ``(P, 2)`` that
    :meth:`Camera.project` maps to them (fixed-point iteration, as OpenCV's
    ``undistortPoints``; converged far below a pixel for these mild lenses)."""
    K = camera.K
    yd = (uv[:, 1] - K[1, 2]) / K[1, 1]
    xd = (uv[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
    k1, k2, p1, p2, k3 = camera.dist
    x, y = xd.copy(), yd.copy()
    for _ in range(20):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        x = (xd - 2.0 * p1 * x * y - p2 * (r2 + 2.0 * x * x)) / radial
        y = (yd - p1 * (r2 + 2.0 * y * y) - 2.0 * p2 * x * y) / radial
    return np.stack([x, y], axis=1)


def _view_background(camera: Camera, first: Camera, first_bg: np.ndarray, panorama: np.ndarray):
    """What ``camera`` sees of the backdrop, which lies at infinity (only directions matter).

    The backdrop is C1's own background image over C1's field of view (each pixel's viewing
    direction projected through ``first``, distortion included) and the panorama everywhere
    else, so that every view sees the same surroundings. The panorama's seam lies on C1's
    optical axis, inside that field of view.
    """
    width, height = camera.image_size
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    xy = _undistort(camera, np.stack([u, v], axis=-1).reshape(-1, 2))
    rays = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1) @ camera.R  # world
    # In C1's field of view: C1's background image.
    ray1 = rays @ first.R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        n1 = ray1[:, :2] / ray1[:, 2:]
    near_axis = (ray1[:, 2] > 0) & (np.abs(n1) < 1.0).all(axis=1)
    n1[~near_axis] = 0.0
    d1 = first.distort(n1)
    K1 = first.K
    uv1 = np.stack(
        [K1[0, 0] * d1[:, 0] + K1[0, 1] * d1[:, 1] + K1[0, 2], K1[1, 1] * d1[:, 1] + K1[1, 2]],
        axis=1,
    )
    inside = near_axis & first.in_image(uv1)
    maps = uv1.reshape(height, width, 2).astype(np.float32)
    seen_by_first = cv2.remap(
        first_bg, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    # Elsewhere: the panorama, azimuth measured from C1's optical axis.
    axis1 = first.R[2]
    azimuth0 = math.atan2(axis1[1], axis1[0])
    azimuth = np.mod(np.arctan2(rays[:, 1], rays[:, 0]) - azimuth0, 2 * np.pi)
    pu = azimuth * _BACKDROP_PX_PER_RAD
    pv = (panorama.shape[0] - 1) / 2 - _BACKDROP_PX_PER_RAD * rays[:, 2] / np.hypot(
        rays[:, 0], rays[:, 1]
    )
    pmaps = np.stack([pu, pv], axis=1).reshape(height, width, 2).astype(np.float32)
    seen = cv2.remap(
        panorama, pmaps[..., 0], pmaps[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )
    return np.where(inside.reshape(height, width, 1), seen_by_first, seen)


@functools.cache
def _normal_table() -> np.ndarray:
    """65536 standard-normal quantiles (float32, unit variance): ``table[uint16]`` is a
    Gaussian sample (tails cut at 4.3 sigma), three times faster than ``standard_normal``."""
    inv = statistics.NormalDist().inv_cdf
    n = 1 << 16
    table = np.array([inv((k + 0.5) / n) for k in range(n)])
    table /= table.std()
    table.setflags(write=False)
    return table.astype(np.float32)


def _check_trajectory(trajectory: np.ndarray) -> np.ndarray:
    traj = np.asarray(trajectory, dtype=np.float64)
    if traj.ndim != 3 or traj.shape[1:] != (3, 3) or traj.shape[0] < 1:
        raise ValueError(f"trajectory must have shape (frames, 3, 3), got {traj.shape}")
    if not np.all(np.isfinite(traj)):
        raise ValueError("trajectory contains non-finite values")
    return traj


def _drift(seed: int, frames: int) -> np.ndarray:
    """Per-frame brightness factors: a slow drift within +-15% over the clip."""
    rng = substream(seed, STREAM_DRIFT)
    cycles = rng.uniform(0.6, 1.2)
    phase = rng.uniform(0, 2 * np.pi)
    x = np.arange(frames) / max(frames - 1, 1)
    return 1.0 + 0.15 * np.sin(2 * np.pi * cycles * x + phase)


def render_frames(
    trajectory: np.ndarray, camera: Camera, *, seed: int = 0, noise: float = 2.0
) -> Iterator[np.ndarray]:
    """Render one BGR uint8 frame ``(height, width, 3)`` per ``(3, 3)`` pose, lazily.

    ``trajectory`` is ``(F, 3, 3)`` shoulder, elbow, wrist in world mm (synthetic or from
    motion capture); the body is placed around the frame-0 shoulder, the subject facing -y, and
    moves with the shoulder where it moves (each frame's body around that frame's shoulder,
    translated, not turned). Deterministic for a seed (background, drift and noise all derive from it).
    """
    traj = _check_trajectory(trajectory)
    seed = check_seed(seed)
    noise = float(noise)
    if not (math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be a non-negative number, got {noise!r}")
    return _render(traj, camera, seed, noise)


def render_views(
    trajectory: np.ndarray, *, seed: int = 0, noise: float = 2.0, views: int = 2
) -> list[Iterator[np.ndarray]]:
    """The frames of every view of a multi-view clip: one lazy iterator per camera of
    :func:`multi_view_cameras` ``(seed, views)``, C1 first, yielding what :func:`write_clip`
    writes for that view (before MJPEG compression). C1's frames are :func:`render_frames`
    ``(trajectory, synth_camera(seed))``; every view films the same body, arm, light and
    backdrop, with its own pixel noise."""
    traj = _check_trajectory(trajectory)
    seed = check_seed(seed)
    noise = float(noise)
    if not (math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be a non-negative number, got {noise!r}")
    return _view_renders(traj, multi_view_cameras(seed, views), seed, noise)


def _view_renders(
    traj: np.ndarray, cameras: list[Camera], seed: int, noise: float
) -> list[Iterator[np.ndarray]]:
    backgrounds: list[np.ndarray | None] = [None]
    if len(cameras) > 1:
        first = cameras[0]
        first_bg = _background(seed, first.image_size)
        panorama = _backdrop(seed)
        backgrounds += [_view_background(c, first, first_bg, panorama) for c in cameras[1:]]
    return [
        _render(traj, camera, seed, noise, view=k, background=background)
        for k, (camera, background) in enumerate(zip(cameras, backgrounds, strict=True))
    ]


def _render(
    traj: np.ndarray,
    camera: Camera,
    seed: int,
    noise: float,
    *,
    view: int = 0,
    background: np.ndarray | None = None,
) -> Iterator[np.ndarray]:
    """The frames of ``camera``: view 0 (C1) with :func:`_background` and the noise stream
    ``[seed, STREAM_NOISE, i]``; view ``k >= 1`` with the given ``background`` (what it sees
    of the backdrop) and the stream ``[seed, STREAM_VIEW_NOISE, k, i]``. The body, the arm and
    the light are the same 3D scene for every view, and so is the brightness drift."""
    width, height = camera.image_size
    eye = camera.centre_world
    base = _background(seed, (width, height)) if background is None else background.copy()
    static_depth = np.full((height, width), np.inf, np.float32)
    # A body that moves with its shoulder is painted every frame; a still one once.
    moving = bool(np.any(traj[:, 0] != traj[0, 0]))
    if not moving:
        _paint(_polys(_body_parts(traj[0, 0]), eye, *_STATIC_DETAIL), camera, base, static_depth)
    drift = _drift(seed, traj.shape[0])
    noise_table = _normal_table() * np.float32(noise)
    arm_img = np.empty_like(base)
    arm_depth = np.empty_like(static_depth)
    for i, joints in enumerate(traj):
        arm_depth.fill(np.inf)
        _paint(_polys(_arm_parts(joints), eye, *_ARM_DETAIL), camera, arm_img, arm_depth)
        frame = base.copy()
        if moving:
            static_depth.fill(np.inf)
            body = _polys(_body_parts(joints[0]), eye, *_STATIC_DETAIL)
            _paint(body, camera, frame, static_depth)
        mask = arm_depth < static_depth
        frame[mask] = arm_img[mask]
        frame = cv2.GaussianBlur(frame, (3, 3), 0.6)
        out = frame.astype(np.float32)
        out *= np.float32(drift[i])
        if noise > 0:
            if view == 0:
                rng = substream(seed, STREAM_NOISE, i)
            else:
                rng = substream(seed, STREAM_VIEW_NOISE, view, i)
            index = np.frombuffer(rng.bytes(2 * out.size), dtype=np.uint16).reshape(out.shape)
            out += noise_table[index]
        out += np.float32(0.5)
        np.clip(out, 0.0, 255.0, out=out)
        yield out.astype(np.uint8)


# --------------------------------------------------------------------------------------------
# Bundles


def sidecar_dict(
    video_name: str, camera: Camera, trajectory: np.ndarray, fps: float, synth: dict
) -> dict:
    """The ``jcmm-clip/1`` sidecar as a dict (key order as written)."""
    return {
        "schema": SCHEMA,
        "video": video_name,
        "fps": float(fps),
        "units": "mm",
        "camera": camera.as_json(),
        "joints": list(JOINTS),
        "parents": list(PARENTS),
        "ground_truth": np.asarray(trajectory, dtype=np.float64).tolist(),
        "synth": synth,
    }


def _dumps(data: dict) -> str:
    """JSON with one top-level key per line and one ground-truth frame (or view) per line."""
    lines = []
    for key, value in data.items():
        if key in ("ground_truth", "views"):
            rows = ",\n  ".join(json.dumps(frame) for frame in value)
            text = f"[\n  {rows}\n ]" if value else "[]"
        else:
            text = json.dumps(value)
        lines.append(f" {json.dumps(key)}: {text}")
    return "{\n" + ",\n".join(lines) + "\n}\n"


def view_name(index: int) -> str:
    """The name of view ``index`` (0-based) of a multi-view clip: ``C1``, ``C2``, ..."""
    return f"C{index + 1}"


def view_video_name(name: str, index: int) -> str:
    """The video file of view ``index`` (0-based) of the multi-view clip ``name``."""
    return f"{name}_{view_name(index)}.avi"


def multi_view_sidecar_dict(
    name: str, cameras: list[Camera], trajectory: np.ndarray, fps: float, synth: dict
) -> dict:
    """The ``jcmm-clip/2`` sidecar of the views ``cameras`` (C1, C2, ...) as a dict: the keys
    of :func:`sidecar_dict` with ``views`` in place of ``video`` and ``camera``."""
    return {
        "schema": MULTI_VIEW_SCHEMA,
        "fps": float(fps),
        "units": "mm",
        "views": [
            {"name": view_name(k), "video": view_video_name(name, k), "camera": c.as_json()}
            for k, c in enumerate(cameras)
        ],
        "joints": list(JOINTS),
        "parents": list(PARENTS),
        "ground_truth": np.asarray(trajectory, dtype=np.float64).tolist(),
        "synth": synth,
    }


#: Every joint (and the hand's tip) must stay this far inside every view of a multi-view clip.
VIEW_MARGIN_PX = 20.0


def check_views(trajectory: np.ndarray, cameras: list[Camera]) -> None:
    """ValueError unless every joint of every frame of ``trajectory`` (``(F, 3, 3)`` world mm),
    and the tip of the hand, projects into every camera's image, :data:`VIEW_MARGIN_PX` inside
    its border, at least 500 mm in front of it. (Occlusion is not checked: a side view may see
    the arm behind the body.)"""
    traj = _check_trajectory(trajectory)
    fore = traj[:, 2] - traj[:, 1]
    norm = np.linalg.norm(fore, axis=1, keepdims=True)
    fore = np.where(norm > 0, fore / np.maximum(norm, 1e-12), _DOWN)
    points = np.concatenate([traj, (traj[:, 2] + HAND_LENGTH * fore)[:, None]], axis=1)
    names = (*JOINTS, "tip of the right hand")
    for k, camera in enumerate(cameras):
        depth = camera.world_to_camera(points)[..., 2]
        uv, _ = camera.project(points)
        ok = (depth >= 500.0) & camera.in_image(uv, margin=VIEW_MARGIN_PX)
        if ok.all():
            continue
        frame, joint = (int(i) for i in np.argwhere(~ok)[0])
        if depth[frame, joint] < 500.0:
            where = f"is {depth[frame, joint]:.0f} mm from its image plane (at least 500 needed)"
        else:
            u, v = uv[frame, joint]
            where = (
                f"projects to ({u:.1f}, {v:.1f}), outside the {camera.width}x{camera.height} "
                f"image less a {VIEW_MARGIN_PX:g} px margin"
            )
        raise ValueError(
            f"view {view_name(k)} of {len(cameras)} loses the arm: at frame {frame} the "
            f"{names[joint]} {where}; use fewer views, another seed or another motion"
        )


def _placement(camera: Camera) -> dict:
    """Where a view stands, seen from the arm region (C1's nominal target): azimuth from the
    subject's front, positive toward the subject's left; elevation; distance."""
    rel = camera.centre_world - VIEW_TARGET
    distance = float(np.linalg.norm(rel))
    azimuth = math.degrees(math.atan2(rel[1], rel[0])) + 90.0
    return {
        "azimuth_deg": round((azimuth + 180.0) % 360.0 - 180.0, 2),
        "elevation_deg": round(math.degrees(math.asin(rel[2] / distance)), 2),
        "distance_mm": round(distance, 1),
    }


def _write_video(path: Path, images: Iterator[np.ndarray], fps: float, size: tuple[int, int]):
    # OpenCV's own MJPEG writer: unlike the FFmpeg backend it honours the quality setting.
    writer = cv2.VideoWriter(
        str(path), cv2.CAP_OPENCV_MJPEG, cv2.VideoWriter_fourcc(*"MJPG"), float(fps), size
    )
    try:
        if not writer.isOpened():
            raise OSError(f"cannot open {path} for writing")
        if not writer.set(cv2.VIDEOWRITER_PROP_QUALITY, VIDEO_QUALITY):
            raise OSError(f"{path}: the MJPEG writer refused quality {VIDEO_QUALITY}")
        for image in images:
            writer.write(image)
    finally:
        writer.release()


def write_clip(
    out_dir: str | os.PathLike,
    *,
    frames: int = 150,
    seed: int = 0,
    noise: float = 2.0,
    motion: str = "mixed",
    name: str = "clip",
    trajectory: np.ndarray | None = None,
    fps: float = 25.0,
    views: int = 1,
    source: dict | None = None,
    body: str = "still",
) -> tuple[Path, Path]:
    """Render and write ``out_dir/<name>.avi`` and ``out_dir/<name>.json``; create ``out_dir``.

    With ``trajectory`` (``(F, 3, 3)`` world mm, e.g. from motion capture) that motion is
    rendered instead of :func:`arm_trajectory` and ``frames``/``motion`` are ignored;
    ``source`` (e.g. ``{"file": "cmu_02_05.bvh", "sha256": ..., "start_s": 0.0}``) says where
    it came from and is kept in the sidecar's ``synth`` block as ``bvh``, so that a recording
    of the clip can say how to render it again.

    With ``views`` N > 1 (at most :data:`MAX_VIEWS`) the same motion is filmed by the N
    cameras of :func:`multi_view_cameras`: ``<name>_C1.avi`` .. ``<name>_CN.avi`` and one
    ``jcmm-clip/2`` sidecar ``<name>.json``; view C1 is the one-view clip's camera and video,
    frame for frame. A motion that leaves a view is refused (:func:`check_views`).

    ``body`` (:data:`BODY_MOTIONS`): ``still`` renders the shoulder where the motion puts it
    (fixed, for a synthetic motion); ``lunge`` moves the whole body by :func:`body_offsets`,
    damped until the arm stays in every view, and says so in the synth block's ``body``;
    ``mocap`` says that ``trajectory``'s own shoulder motion is the body's (it needs one).
    Wherever the shoulder moves, the body is rendered around it, frame by frame.

    Returns ``(video, sidecar)`` (the first view's video). Raises ``OSError`` when the files
    cannot be written and ``ValueError`` for bad arguments. Every file is written under a
    temporary name and moved into place, so a failure leaves no half-written bundle.
    """
    if not name or any(sep in name for sep in ("/", "\\")) or name.startswith("."):
        raise ValueError(f"name must be a plain file stem, got {name!r}")
    seed = check_seed(seed)
    noise = float(noise)
    if not (math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be a non-negative number, got {noise!r}")
    if body not in BODY_MOTIONS:
        raise ValueError(f"unknown body motion {body!r}; choose from {', '.join(BODY_MOTIONS)}")
    if body == "mocap" and trajectory is None:
        raise ValueError("body 'mocap' needs a trajectory (a motion capture's own)")
    cameras = multi_view_cameras(seed, views)
    camera = cameras[0]
    synth: dict = {"seed": seed, "noise": noise}
    if trajectory is None:
        traj, info = _trajectory_info(frames, seed, motion, fps)
        synth["motion"] = motion
    else:
        traj = _check_trajectory(trajectory)
        synth["motion"] = "external"
        if source is not None:
            synth["bvh"] = dict(source)
        info = {"peak_wrist_speed_m_s": _peak_speed(traj, fps)}
    if body == "lunge":  # damped until it stays in every view: checked there
        traj, info["body"] = _lunging(traj, cameras, seed, fps)
        info["peak_wrist_speed_m_s"] = _peak_speed(traj, fps)
    else:
        if body == "mocap":
            info["body"] = {"motion": "mocap"}
        if views > 1:
            check_views(traj, cameras)
    synth.update(
        {
            "version": SYNTH_VERSION,
            "frames": int(traj.shape[0]),
            **info,
            "radii_mm": {
                "upper_arm": UPPER_ARM_RADIUS,
                "forearm": FOREARM_RADIUS,
                "hand": HAND_RADIUS,
            },
            "hand_length_mm": HAND_LENGTH,
            "colours_bgr": {k: list(v) for k, v in COLOURS.items()},
            "brightness_drift": 0.15,
            "video_quality": VIDEO_QUALITY,
        }
    )
    if views > 1:
        synth["views"] = [{"name": view_name(k), **_placement(c)} for k, c in enumerate(cameras)]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if views == 1:
        videos = [out / f"{name}.avi"]
        text = _dumps(sidecar_dict(videos[0].name, camera, traj, fps, synth))
    else:
        videos = [out / view_video_name(name, k) for k in range(views)]
        text = _dumps(multi_view_sidecar_dict(name, cameras, traj, fps, synth))
    sidecar = out / f"{name}.json"
    tmp_videos = [v.with_name(f".{v.stem}.tmp.avi") for v in videos]
    tmp_sidecar = out / f".{name}.tmp.json"
    try:
        renders = _view_renders(traj, cameras, seed, noise)
        for cam, images, tmp in zip(cameras, renders, tmp_videos, strict=True):
            _write_video(tmp, images, fps, cam.image_size)
        tmp_sidecar.write_text(text, encoding="utf-8")
        for tmp, video in zip(tmp_videos, videos, strict=True):
            os.replace(tmp, video)
        os.replace(tmp_sidecar, sidecar)
    finally:
        for tmp in (*tmp_videos, tmp_sidecar):
            try:
                tmp.unlink()
            except OSError:
                pass
    return videos[0], sidecar


def black_out(video: str | os.PathLike, from_frame: int) -> None:
    """Rewrite the MJPG ``video`` with every frame from ``from_frame`` on black, same size and
    fps (its sidecar, camera and ground truth, is left as it is): a clip on which the arm
    disappears, for checking that lost frames are found."""
    from jcmm_viz.clip import load_clip

    video = Path(video)
    clip = load_clip(video)
    frames = [image.copy() for _, image in clip.frames()]
    tmp = video.with_name("." + video.name + ".tmp.avi")
    writer = cv2.VideoWriter(
        str(tmp), cv2.VideoWriter_fourcc(*"MJPG"), clip.fps, clip.camera.image_size
    )
    try:
        for i, image in enumerate(frames):
            writer.write(image if i < from_frame else np.zeros_like(image))
    finally:
        writer.release()
    tmp.replace(video)
