"""Calibrated pinhole camera with OpenCV lens distortion: pure, batched projection.

Conventions (the same as OpenCV's):

* world -> camera: ``x_cam = R @ x_world + t`` (R, t are the extrinsics).
* camera axes: x right, y down, z forward (the optical axis); a point is in front of
  the camera when ``z > 0``.
* normalised coordinates ``x' = X / Z``, ``y' = Y / Z``; distortion
  ``dist = [k1, k2, p1, p2, k3]``::

      r2 = x'^2 + y'^2
      radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
      x'' = x' radial + 2 p1 x' y' + p2 (r2 + 2 x'^2)
      y'' = y' radial + p1 (r2 + 2 y'^2) + 2 p2 x' y'

* pixels: ``u = fx x'' + s y'' + cx``, ``v = fy y'' + cy`` with ``K = [[fx, s, cx],
  [0, fy, cy], [0, 0, 1]]``; ``(0, 0)`` is the centre of the top-left pixel.

Every function takes arrays of shape ``(..., 3)`` and keeps the leading shape.

Every rule about a camera's parameters lives here (shapes, finiteness, the form of ``K``, ``R``
a rotation, at most five distortion coefficients, the image size), and so does the rule of
what is in front of it (:data:`MIN_DEPTH_MM`). A ValueError's message starts with the offending
parameter (``K[1][0] must be 0 ...``), so a reader whose file uses the same names can report it
under its own prefix.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Camera", "MIN_DEPTH_MM", "MIN_FOCAL_PX", "ROTATION_TOLERANCE"]

#: The shortest focal length (fx, fy) a camera may have, in pixels: below one pixel the
#: whole half-space in front of the camera projects into a pixel or two (a field of view of
#: about 180 degrees), which no real calibration gives.
MIN_FOCAL_PX = 1.0

#: Points closer to the image plane than this (in mm) count as behind the camera.
MIN_DEPTH_MM = 1.0

#: ``R @ R.T`` of a calibration may differ from the identity by this much (rounded output):
#: :meth:`Camera.from_calibration` snaps such an R to the nearest rotation.
ROTATION_TOLERANCE = 1e-4
# What the constructor itself takes for a rotation: one to working precision.
_ROTATION_ATOL = 1e-6
# Below this, snapping would only add rounding of its own.
_SNAP_ABOVE = 1e-9

_K_FORM = "[[fx, s, cx], [0, fy, cy], [0, 0, 1]]"
_WHAT = {
    "K": "a 3x3 array of numbers",
    "R": "a 3x3 rotation matrix (world -> camera)",
    "t": "an array of 3 numbers [tx, ty, tz] (mm)",
    "dist": "at most 5 numbers [k1, k2, p1, p2, k3]",
    "image_size": "[width, height], two positive integers (pixels)",
}


def _number(value: float) -> str:
    """A float as it would be written: ``60`` rather than ``60.0``."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def _shown(value: Any) -> str:
    if isinstance(value, (list, tuple)) and all(isinstance(v, numbers.Real) for v in value):
        return "[" + ", ".join(_number(v) for v in value) + "]"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _parameter(name: str, value: Any, shape: tuple[int, ...] | None) -> np.ndarray:
    """``value`` as a float64 copy of ``shape`` (None: flattened), every entry finite."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {_WHAT[name]}, got {_shown(value)}") from None
    if shape is None:
        array = array.reshape(-1)
    elif array.shape != shape:
        raise ValueError(f"{name} must be {_WHAT[name]}, got shape {array.shape}")
    bad = np.argwhere(~np.isfinite(array))
    if bad.size:
        where = "".join(f"[{i}]" for i in bad[0])
        raise ValueError(f"{name}{where} must be a finite number, got {array[tuple(bad[0])]}")
    return array


def _check_intrinsics(K: np.ndarray) -> None:
    for (r, c), role in (((0, 0), "fx"), ((1, 1), "fy")):
        if K[r, c] <= 0:
            raise ValueError(
                f"K[{r}][{c}] ({role}, the focal length in pixels) must be > 0, "
                f"got {_number(K[r, c])}"
            )
        if K[r, c] < MIN_FOCAL_PX:
            raise ValueError(
                f"K[{r}][{c}] ({role}, the focal length in pixels) must be at least "
                f"{MIN_FOCAL_PX:g} pixel (a real lens is tens to thousands), got {_number(K[r, c])}"
            )
    for r, c in ((1, 0), (2, 0), (2, 1)):
        if K[r, c] != 0:
            raise ValueError(f"K[{r}][{c}] must be 0 (K is {_K_FORM}), got {_number(K[r, c])}")
    if not np.isclose(K[2, 2], 1.0):
        raise ValueError(f"K[2][2] must be 1, got {_number(K[2, 2])}")


def _check_rotation(R: np.ndarray, tolerance: float) -> float:
    """How far ``R @ R.T`` is from the identity; ValueError unless R is a rotation within
    ``tolerance``."""
    deviation = float(np.max(np.abs(R @ R.T - np.eye(3))))
    if deviation > tolerance:
        raise ValueError(
            f"R is not a rotation matrix: R @ R.T differs from the identity by "
            f"{deviation:.3g} (tolerance {tolerance:g}); its rows must be orthonormal unit vectors"
        )
    det = float(np.linalg.det(R))
    if det < 0:
        raise ValueError(
            f"R is not a rotation matrix: det(R) = {det:.3g}, a reflection "
            f"(a rotation has det +1; OpenCV camera axes are x right, y down, z forward)"
        )
    return deviation


def _check_distortion(dist: np.ndarray) -> None:
    if dist.size > 5:
        hint = (
            " (the rational, thin-prism and tilted models are not supported)"
            if dist.size in (8, 12, 14)
            else ""
        )
        raise ValueError(f"dist must be {_WHAT['dist']}, got {dist.size}{hint}")


def _image_size(value: Any) -> tuple[int, int]:
    try:
        size = tuple(value)
    except TypeError:
        size = ()
    if len(size) != 2 or not all(
        isinstance(v, numbers.Real)
        and not isinstance(v, bool)
        and np.isfinite(v)
        and float(v).is_integer()
        and v > 0
        for v in size
    ):
        raise ValueError(f"image_size must be {_WHAT['image_size']}, got {_shown(value)}")
    return int(size[0]), int(size[1])


def _as_points(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.shape[-1:] != (3,):
        raise ValueError(f"expected points of shape (..., 3), got {points.shape}")
    return points


def _in_front(depth: np.ndarray) -> np.ndarray:
    return depth >= MIN_DEPTH_MM


@dataclass(frozen=True, eq=False)
class Camera:
    """Intrinsics ``K`` (3, 3), distortion ``dist`` (5,), extrinsics ``R`` (3, 3), ``t`` (3,).

    ``image_size`` is ``(width, height)`` in pixels. Raises ValueError for parameters that
    do not describe such a camera; :meth:`from_calibration` also takes a rounded ``R``.
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    image_size: tuple[int, int]
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        # Copies: the camera freezes its arrays and must not freeze or follow the caller's.
        # The checks run in the order a sidecar lists the parameters.
        image_size = _image_size(self.image_size)
        K = _parameter("K", self.K, (3, 3))
        _check_intrinsics(K)
        R = _parameter("R", self.R, (3, 3))
        _check_rotation(R, _ROTATION_ATOL)
        t = _parameter("t", self.t, None)
        if t.shape != (3,):
            raise ValueError(f"t must be {_WHAT['t']}, got {t.size} numbers")
        dist = _parameter("dist", self.dist, None)
        _check_distortion(dist)
        dist = np.concatenate([dist, np.zeros(5 - dist.size)])
        for name, value in (("K", K), ("R", R), ("t", t), ("dist", dist)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "image_size", image_size)

    @classmethod
    def from_calibration(
        cls,
        K: Any,
        R: Any,
        t: Any,
        image_size: Any,
        dist: Any = None,
    ) -> Camera:
        """A camera from calibration output as it is written down: an ``R`` whose ``R @ R.T``
        is within :data:`ROTATION_TOLERANCE` of the identity (a few digits too few) is snapped
        to the nearest rotation; anything worse is refused. ``dist`` None means none."""
        R = _parameter("R", R, (3, 3))
        if _check_rotation(R, ROTATION_TOLERANCE) > _SNAP_ABOVE:
            u, _, vt = np.linalg.svd(R)
            R = u @ vt
        return cls(K=K, R=R, t=t, image_size=image_size, dist=np.zeros(5) if dist is None else dist)

    def as_json(self) -> dict:
        """The camera as a sidecar's ``camera`` object (``image_size``, ``K``, ``dist``, ``R``,
        ``t`` as plain lists): what :meth:`from_calibration` reads back."""
        return {
            "image_size": [int(self.width), int(self.height)],
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
            "R": self.R.tolist(),
            "t": self.t.tolist(),
        }

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    @property
    def centre_world(self) -> np.ndarray:
        """The camera's optical centre in world coordinates, ``-R^T t``."""
        return -self.R.T @ self.t

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """``(..., 3)`` world points -> ``(..., 3)`` camera-frame points, ``R x + t``."""
        points = _as_points(points)
        return points @ self.R.T + self.t

    def camera_to_world(self, points: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`world_to_camera`: ``R^T (x - t)``."""
        points = _as_points(points)
        return (points - self.t) @ self.R

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Normalised ``(..., 2)`` coordinates -> distorted normalised coordinates."""
        out = np.empty(np.shape(xy))
        self._distort_into(xy[..., 0], xy[..., 1], out)
        return out

    def _distort_into(self, x: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
        """Distorted ``x``, ``y`` written to ``out[..., 0]``, ``out[..., 1]``."""
        k1, k2, p1, p2, k3 = self.dist
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        np.add(x * radial + 2.0 * p1 * x * y, p2 * (r2 + 2.0 * x * x), out=out[..., 0])
        np.add(y * radial + p1 * (r2 + 2.0 * y * y), 2.0 * p2 * x * y, out=out[..., 1])

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project ``(..., 3)`` world points to ``(..., 2)`` pixels, distortion included.

        Returns ``(uv, in_front)``: ``in_front`` is ``(...)`` bool, False for points less than
        :data:`MIN_DEPTH_MM` in front of the camera; their ``uv`` is NaN.
        """
        cam = self.world_to_camera(points)
        depth = cam[..., 2]
        in_front = _in_front(depth)
        safe_depth = np.where(in_front, depth, 1.0)
        xy = np.empty(cam.shape[:-1] + (2,))
        self._distort_into(cam[..., 0] / safe_depth, cam[..., 1] / safe_depth, xy)
        K = self.K
        x, y = xy[..., 0], xy[..., 1]
        uv = np.empty_like(xy)
        np.add(K[0, 0] * x + K[0, 1] * y, K[0, 2], out=uv[..., 0])
        np.add(K[1, 1] * y, K[1, 2], out=uv[..., 1])
        if not in_front.all():
            uv[~in_front] = np.nan
        return uv, in_front

    def projection_jacobian(self, points: np.ndarray, step: float = 1.0) -> np.ndarray:
        """``(..., 3)`` world points -> ``(..., 2, 3)``: ``d uv / d x`` at each point, distortion
        included, by central differences of ``step`` mm along each world axis (the projection
        is smooth where a point is in front; its error is ``O(step^2)``, far below a pixel's
        millionth at a few metres). Without distortion it is ``fx / Z`` across and ``-fx X /
        Z^2`` along the depth in camera axes, rotated into the world's. NaN for points less
        than ``step`` + :data:`MIN_DEPTH_MM` in front of the camera.

        It maps a small 3D step to its image motion, ``duv = J @ dx``: how a joint's image
        motion in several views gives back its step in 3D (jcmm_viz.flow).
        """
        points = _as_points(points)
        if not step > 0:
            raise ValueError(f"step must be > 0, got {step}")
        offsets = np.eye(3) * step  # (3 axes, 3)
        ahead = points[..., None, :] + offsets
        behind = points[..., None, :] - offsets
        uv_ahead, front_ahead = self.project(ahead)  # (..., 3, 2)
        uv_behind, front_behind = self.project(behind)
        jacobian = np.swapaxes((uv_ahead - uv_behind) / (2.0 * step), -1, -2)
        unseen = ~(front_ahead.all(axis=-1) & front_behind.all(axis=-1))
        if unseen.any():
            jacobian[unseen] = np.nan
        return jacobian

    def in_front(self, points: np.ndarray) -> np.ndarray:
        """``(..., 3)`` world points -> ``(...)`` bool: at least :data:`MIN_DEPTH_MM` in front
        of the camera (the points :meth:`project` projects)."""
        return _in_front(self.world_to_camera(points)[..., 2])

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """``(..., 2)`` pixels -> ``(...)`` bool: inside the image shrunk by ``margin`` px.

        NaN pixels (points behind the camera) are outside.
        """
        uv = np.asarray(uv, dtype=np.float64)
        u, v = uv[..., 0], uv[..., 1]
        with np.errstate(invalid="ignore"):
            return (
                (u >= -0.5 + margin)
                & (u <= self.width - 0.5 - margin)
                & (v >= -0.5 + margin)
                & (v <= self.height - 0.5 - margin)
            )

    def ray_directions(self, uv: np.ndarray) -> np.ndarray:
        """Undistorted ``(..., 2)`` pixels -> unit world-frame viewing directions ``(..., 3)``.

        Ignores distortion; used for geometry hints (depth branches), never for scoring.
        """
        uv = np.asarray(uv, dtype=np.float64)
        K = self.K
        y = (uv[..., 1] - K[1, 2]) / K[1, 1]
        x = (uv[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        d_cam = np.stack([x, y, np.ones_like(x)], axis=-1)
        d_world = d_cam @ self.R
        return d_world / np.linalg.norm(d_world, axis=-1, keepdims=True)

    @staticmethod
    def look_at(
        eye: np.ndarray,
        target: np.ndarray,
        up: np.ndarray,
        K: np.ndarray,
        image_size: tuple[int, int],
        dist: np.ndarray | None = None,
    ) -> Camera:
        """A camera at ``eye`` whose optical axis points at ``target``, image ``v`` against ``up``."""
        eye = np.asarray(eye, dtype=np.float64)
        forward = np.asarray(target, dtype=np.float64) - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(up, dtype=np.float64))
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        R = np.stack([right, down, forward])
        t = -R @ eye
        return Camera(
            K=K, R=R, t=t, image_size=image_size, dist=np.zeros(5) if dist is None else dist
        )
