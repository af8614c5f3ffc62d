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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Camera", "MIN_DEPTH_MM"]

#: Points closer to the image plane than this (in mm) count as behind the camera.
MIN_DEPTH_MM = 1.0


def _as_points(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.shape[-1:] != (3,):
        raise ValueError(f"expected points of shape (..., 3), got {points.shape}")
    return points


@dataclass(frozen=True, eq=False)
class Camera:
    """Intrinsics ``K`` (3, 3), distortion ``dist`` (5,), extrinsics ``R`` (3, 3), ``t`` (3,).

    ``image_size`` is ``(width, height)`` in pixels.
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    image_size: tuple[int, int]
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        # Copies: the camera freezes its arrays and must not freeze or follow the caller's.
        K = np.array(self.K, dtype=np.float64)
        R = np.array(self.R, dtype=np.float64)
        t = np.array(self.t, dtype=np.float64).reshape(-1)
        dist = np.array(self.dist, dtype=np.float64).reshape(-1)
        if K.shape != (3, 3) or R.shape != (3, 3) or t.shape != (3,):
            raise ValueError("K and R must be 3x3 and t of length 3")
        if dist.size > 5:
            raise ValueError("dist has at most 5 coefficients [k1, k2, p1, p2, k3]")
        dist = np.concatenate([dist, np.zeros(5 - dist.size)])
        for name, value in (("K", K), ("R", R), ("t", t), ("dist", dist)):
            if not np.all(np.isfinite(value)):
                raise ValueError(f"camera {name} contains a non-finite value")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0:
            raise ValueError("K must be upper triangular with positive focal lengths")
        if not np.isclose(K[2, 2], 1.0):
            raise ValueError("K[2][2] must be 1")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError("R must be a rotation matrix (orthonormal, det +1)")
        width, height = (int(v) for v in self.image_size)
        if width <= 0 or height <= 0:
            raise ValueError("image_size must be two positive integers")
        for name, value in (("K", K), ("R", R), ("t", t), ("dist", dist)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "image_size", (width, height))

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
        in_front = depth >= MIN_DEPTH_MM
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
