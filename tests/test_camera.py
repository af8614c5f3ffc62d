"""Unit tests of jcmm_viz.camera.Camera: projection, frames, validation, rays."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from jcmm_viz.camera import MIN_DEPTH_MM, Camera

K_PLAIN = np.array([[500.0, 0.0, 320.0], [0.0, 480.0, 240.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.21, 0.08, 0.0013, -0.0009, -0.012])  # k1, k2, p1, p2, k3


def rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    return cv2.Rodrigues(np.array([rx, ry, rz], dtype=np.float64))[0]


def rotated_camera(dist: np.ndarray = DIST, K: np.ndarray = K_PLAIN) -> Camera:
    return Camera(
        K=K,
        R=rotation(0.3, -0.5, 0.2),
        t=np.array([120.0, -80.0, 950.0]),
        image_size=(640, 480),
        dist=dist,
    )


def points_in_front(cam: Camera, n: int, rng: np.random.Generator) -> np.ndarray:
    """World points inside a moderate field of view, 0.5 to 4 m in front of ``cam``."""
    z = rng.uniform(500.0, 4000.0, n)
    x = rng.uniform(-0.5, 0.5, n) * z
    y = rng.uniform(-0.4, 0.4, n) * z
    return cam.camera_to_world(np.stack([x, y, z], axis=1))


# ----------------------------------------------------------------------------- projection


def test_project_matches_cv2_project_points_with_distortion() -> None:
    rng = np.random.default_rng(1)
    cam = rotated_camera()
    world = points_in_front(cam, 500, rng)
    rvec = cv2.Rodrigues(cam.R)[0]
    expected = cv2.projectPoints(world, rvec, cam.t, cam.K, cam.dist)[0].reshape(-1, 2)
    uv, in_front = cam.project(world)
    assert in_front.all()
    np.testing.assert_allclose(uv, expected, rtol=0, atol=1e-6)
    # The distortion is not negligible: the test would notice it being ignored.
    undistorted = cv2.projectPoints(world, rvec, cam.t, cam.K, np.zeros(5))[0].reshape(-1, 2)
    assert np.abs(undistorted - expected).max() > 5.0


def test_project_exact_values_without_distortion() -> None:
    cam = Camera(K=K_PLAIN, R=np.eye(3), t=np.zeros(3), image_size=(640, 480))
    uv, in_front = cam.project(np.array([[100.0, -50.0, 1000.0], [0.0, 0.0, 2000.0]]))
    # u = fx X / Z + cx, v = fy Y / Z + cy
    assert in_front.tolist() == [True, True]
    np.testing.assert_allclose(uv[0], [500 * 0.1 + 320, 480 * -0.05 + 240], rtol=0, atol=1e-12)
    np.testing.assert_allclose(uv[1], [320.0, 240.0], rtol=0, atol=1e-12)


def test_project_exact_values_with_translation_and_skew() -> None:
    K = np.array([[400.0, 3.0, 100.0], [0.0, 410.0, 80.0], [0.0, 0.0, 1.0]])
    cam = Camera(K=K, R=np.eye(3), t=[10.0, 20.0, 500.0], image_size=(200, 160))
    uv, _ = cam.project([30.0, -20.0, 500.0])  # camera frame (40, 0, 1000)
    x, y = 40.0 / 1000.0, 0.0
    np.testing.assert_allclose(uv, [400 * x + 3 * y + 100, 410 * y + 80], rtol=0, atol=1e-12)


def test_project_exact_value_with_radial_distortion_only() -> None:
    cam = Camera(K=K_PLAIN, R=np.eye(3), t=np.zeros(3), image_size=(640, 480), dist=[0.1])
    uv, _ = cam.project([300.0, 400.0, 1000.0])  # x' = 0.3, y' = 0.4, r2 = 0.25
    radial = 1 + 0.1 * 0.25
    np.testing.assert_allclose(uv, [500 * 0.3 * radial + 320, 480 * 0.4 * radial + 240], atol=1e-12)
    np.testing.assert_array_equal(cam.dist, [0.1, 0, 0, 0, 0])


@pytest.mark.parametrize("shape", [(), (1,), (7,), (2, 5), (3, 1, 4)])
def test_project_preserves_batch_shape(shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(2)
    cam = rotated_camera()
    flat = points_in_front(cam, int(np.prod(shape)), rng)
    points = flat.reshape(*shape, 3)
    uv, in_front = cam.project(points)
    assert uv.shape == (*shape, 2)
    assert in_front.shape == shape
    flat_uv, _ = cam.project(flat)
    np.testing.assert_array_equal(uv.reshape(-1, 2), flat_uv)
    assert cam.world_to_camera(points).shape == (*shape, 3)
    assert cam.camera_to_world(points).shape == (*shape, 3)


def test_project_rejects_points_without_three_coordinates() -> None:
    cam = rotated_camera()
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        cam.project(np.zeros((4, 2)))
    with pytest.raises(ValueError):
        cam.world_to_camera(np.zeros(4))


def test_points_behind_or_too_close_are_not_in_front_and_nan() -> None:
    cam = rotated_camera()
    cam_pts = np.array(
        [
            [10.0, 5.0, 1000.0],  # in front
            [10.0, 5.0, -1000.0],  # behind
            [0.0, 0.0, 0.0],  # at the optical centre
            [0.0, 0.0, 0.5 * MIN_DEPTH_MM],  # in front but closer than MIN_DEPTH_MM
            [0.0, 0.0, MIN_DEPTH_MM],  # exactly at the limit: in front
            [1e3, -1e3, -1e-3],
        ]
    )
    uv, in_front = cam.project(cam.camera_to_world(cam_pts))
    assert in_front.tolist() == [True, False, False, False, True, False]
    assert np.isfinite(uv[in_front]).all()
    assert np.isnan(uv[~in_front]).all()
    assert not cam.in_image(uv[~in_front]).any()


def test_single_point_behind_gives_nan() -> None:
    cam = Camera(K=K_PLAIN, R=np.eye(3), t=np.zeros(3), image_size=(640, 480))
    uv, in_front = cam.project([0.0, 0.0, -5.0])
    assert uv.shape == (2,) and np.isnan(uv).all()
    assert not bool(in_front)


# ----------------------------------------------------------------------------- frames


def test_world_camera_round_trip() -> None:
    rng = np.random.default_rng(3)
    cam = rotated_camera()
    world = rng.normal(0.0, 1000.0, (50, 3))
    cam_pts = cam.world_to_camera(world)
    np.testing.assert_allclose(cam_pts, world @ cam.R.T + cam.t, atol=1e-9)
    np.testing.assert_allclose(cam.camera_to_world(cam_pts), world, atol=1e-9)
    np.testing.assert_allclose(cam.world_to_camera(cam.camera_to_world(world)), world, atol=1e-9)


def test_centre_world_maps_to_camera_origin() -> None:
    cam = rotated_camera()
    np.testing.assert_allclose(cam.centre_world, -cam.R.T @ cam.t, atol=1e-12)
    np.testing.assert_allclose(cam.world_to_camera(cam.centre_world), np.zeros(3), atol=1e-9)


@pytest.mark.parametrize(
    "eye, target, up",
    [
        ([0.0, -2500.0, 1200.0], [0.0, 0.0, 1200.0], [0.0, 0.0, 1.0]),
        ([300.0, -1800.0, 400.0], [-100.0, 200.0, 1500.0], [0.0, 0.0, 1.0]),
        ([1.0, 2.0, 3.0], [500.0, -40.0, -900.0], [0.0, 1.0, 0.0]),
    ],
)
def test_look_at_puts_target_at_principal_point(eye, target, up) -> None:
    cam = Camera.look_at(eye, target, up, K_PLAIN, (640, 480))
    np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(cam.R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(cam.centre_world, eye, atol=1e-9)
    uv, in_front = cam.project(np.asarray(target))
    assert bool(in_front)
    np.testing.assert_allclose(uv, [320.0, 240.0], atol=1e-9)
    # The optical axis points at the target; "up" shows as smaller v (image y is down).
    forward = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    np.testing.assert_allclose(cam.R[2], forward, atol=1e-12)
    above, _ = cam.project(np.asarray(target) + 100.0 * np.asarray(up))
    assert above[1] < 240.0
    assert above[0] == pytest.approx(320.0, abs=1e-6)


def test_look_at_keeps_distortion() -> None:
    cam = Camera.look_at([0, -1000, 0], [0, 0, 0], [0, 0, 1], K_PLAIN, (640, 480), dist=DIST)
    np.testing.assert_array_equal(cam.dist, DIST)


# ----------------------------------------------------------------------------- image bounds


def test_in_image_bounds_and_margin() -> None:
    cam = Camera(K=K_PLAIN, R=np.eye(3), t=np.zeros(3), image_size=(640, 480))
    uv = np.array(
        [
            [-0.5, -0.5],  # outer corner of the top-left pixel: inside
            [639.5, 479.5],  # outer corner of the bottom-right pixel: inside
            [-0.51, 10.0],
            [10.0, 479.51],
            [639.51, 10.0],
            [320.0, 240.0],
            [np.nan, 240.0],
            [5.0, 5.0],
        ]
    )
    assert cam.in_image(uv).tolist() == [True, True, False, False, False, True, False, True]
    assert cam.in_image(uv, margin=10.0).tolist() == [False] * 5 + [True, False, False]
    assert cam.in_image(uv.reshape(2, 4, 2)).shape == (2, 4)


# ----------------------------------------------------------------------------- validation


def _kwargs(**changes):
    base = dict(K=K_PLAIN, R=np.eye(3), t=np.zeros(3), image_size=(640, 480), dist=np.zeros(5))
    base.update(changes)
    return base


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"K": np.eye(2)}, "3x3"),
        ({"K": np.diag([500.0, -480.0, 1.0])}, r"K\[1\]\[1\] \(fy, .*\) must be > 0, got -480$"),
        ({"K": np.diag([0.0, 480.0, 1.0])}, r"K\[0\]\[0\] \(fx, .*\) must be > 0, got 0$"),
        ({"K": np.array([[500.0, 0, 320], [1.0, 480, 240], [0, 0, 1]])}, r"K\[1\]\[0\] must be 0"),
        ({"K": np.array([[500.0, 0, 320], [0, 480, 240], [0, 0, 2]])}, r"K\[2\]\[2\]"),
        (
            {"K": np.array([[np.nan, 0, 320], [0, 480, 240], [0, 0, 1]])},
            r"K\[0\]\[0\] must be a finite",
        ),
        ({"R": np.zeros((3, 3))}, "rotation"),
        ({"R": np.diag([1.0, 1.0, -1.0])}, "rotation"),  # a reflection
        ({"R": 2.0 * np.eye(3)}, "rotation"),
        ({"R": np.eye(4)}, "3x3"),
        ({"R": np.full((3, 3), np.inf)}, r"R\[0\]\[0\] must be a finite number, got inf"),
        ({"t": np.zeros(4)}, "3 numbers"),
        ({"t": [0.0, np.nan, 1.0]}, r"t\[1\] must be a finite number, got nan"),
        ({"dist": np.zeros(6)}, "at most 5"),
        ({"dist": [0.1, np.inf]}, r"dist\[1\] must be a finite"),
        ({"image_size": (0, 480)}, "positive"),
        ({"image_size": (640, -1)}, "positive"),
        ({"image_size": (640,)}, None),
        ({"image_size": (640, 480, 3)}, None),
        ({"image_size": (np.nan, 480)}, None),
    ],
)
def test_constructor_rejects_bad_parameters(changes, message) -> None:
    with pytest.raises(ValueError, match=message):
        Camera(**_kwargs(**changes))


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"K": np.eye(2)}, r"^K must be a 3x3 array of numbers, got shape \(2, 2\)$"),
        ({"K": [[1, 2], [3]]}, r"^K must be a 3x3 array of numbers, got \[\[1, 2\], \[3\]\]$"),
        (
            {"K": np.array([[500.0, 0, 320], [0, 480, 240], [0, 0.5, 1]])},
            r"^K\[2\]\[1\] must be 0 \(K is \[\[fx, s, cx\], \[0, fy, cy\], \[0, 0, 1\]\]\), got 0.5$",
        ),
        (
            {"K": np.array([[500.0, 0, 320], [0, 480, 240], [0, 0, 2]])},
            r"^K\[2\]\[2\] must be 1, got 2$",
        ),
        (
            {"R": 2.0 * np.eye(3)},
            r"^R is not a rotation matrix: R @ R.T differs from the identity by 3 \(tolerance 1e-06\)",
        ),
        (
            {"R": np.diag([1.0, 1.0, -1.0])},
            r"^R is not a rotation matrix: det\(R\) = -1, a reflection",
        ),
        (
            {"dist": np.zeros(8)},
            r"^dist must be at most 5 numbers .*, got 8 \(the rational, thin-prism and tilted models are not supported\)$",
        ),
        ({"dist": np.zeros(6)}, r"^dist must be at most 5 numbers \[k1, k2, p1, p2, k3\], got 6$"),
        (
            {"image_size": (64.5, 48)},
            r"^image_size must be \[width, height\], two positive integers \(pixels\), got \[64.5, 48\]$",
        ),
        ({"image_size": ("64", "48")}, r"^image_size must be"),
        ({"image_size": (True, 48)}, r"^image_size must be"),
        ({"image_size": "64x48"}, r"^image_size must be .*, got '64x48'$"),
        ({"image_size": 640}, r"^image_size must be .*, got 640$"),
    ],
)
def test_constructor_names_the_parameter_first(changes, message) -> None:
    # A reader puts its own prefix before the message ("camera." in a sidecar).
    with pytest.raises(ValueError, match=message):
        Camera(**_kwargs(**changes))


def test_from_calibration_snaps_a_rounded_rotation() -> None:
    R = rotation(0.3, -0.5, 0.2)
    rounded = np.round(R, 5)
    assert np.abs(rounded @ rounded.T - np.eye(3)).max() > 1e-6  # the constructor refuses it
    with pytest.raises(ValueError, match="tolerance 1e-06"):
        Camera(**_kwargs(R=rounded))
    cam = Camera.from_calibration(K_PLAIN, rounded, [0.0, 0.0, 1000.0], (640, 480))
    np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(cam.R, R, atol=1e-5)
    np.testing.assert_array_equal(cam.dist, np.zeros(5))
    # An exact rotation is taken as it is, bit for bit.
    exact = Camera.from_calibration(K_PLAIN, R, np.zeros(3), (640, 480), dist=DIST)
    np.testing.assert_array_equal(exact.R, R)
    np.testing.assert_array_equal(exact.dist, DIST)


@pytest.mark.parametrize(
    "R, message",
    [
        (
            np.round(rotation(0.3, -0.5, 0.2), 2),
            r"^R is not a rotation matrix: .* \(tolerance 0.0001\)",
        ),
        (-np.eye(3), r"^R is not a rotation matrix: det\(R\) = -1"),
        (np.eye(4), r"^R must be a 3x3 rotation matrix"),
        ([[1.0, 0, 0], [0, np.nan, 0], [0, 0, 1]], r"^R\[1\]\[1\] must be a finite number"),
    ],
)
def test_from_calibration_refuses_what_is_not_a_rotation(R, message) -> None:
    with pytest.raises(ValueError, match=message):
        Camera.from_calibration(K_PLAIN, R, np.zeros(3), (640, 480))


def test_from_calibration_checks_the_rest_like_the_constructor() -> None:
    with pytest.raises(ValueError, match=r"^K\[0\]\[0\] \(fx"):
        Camera.from_calibration(np.diag([-1.0, 1.0, 1.0]), np.eye(3), np.zeros(3), (640, 480))
    with pytest.raises(ValueError, match=r"^image_size must be"):
        Camera.from_calibration(K_PLAIN, np.eye(3), np.zeros(3), (0, 480))


def test_in_front_is_what_project_projects() -> None:
    cam = rotated_camera()
    depths = np.array([-5.0, 0.0, 0.5 * MIN_DEPTH_MM, MIN_DEPTH_MM, 2.0, 1e4])
    world = cam.camera_to_world(np.stack([np.zeros(6), np.zeros(6), depths], axis=1))
    assert cam.in_front(world).tolist() == [False, False, False, True, True, True]
    np.testing.assert_array_equal(cam.in_front(world), cam.project(world)[1])
    assert cam.in_front(world.reshape(2, 3, 3)).shape == (2, 3)


def test_constructor_normalises_inputs() -> None:
    cam = Camera(
        **_kwargs(
            K=K_PLAIN.tolist(), t=[[1.0], [2.0], [3.0]], dist=[0.1, 0.2], image_size=[64.0, 48]
        )
    )
    assert cam.K.dtype == np.float64 and cam.K.shape == (3, 3)
    np.testing.assert_array_equal(cam.t, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(cam.dist, [0.1, 0.2, 0.0, 0.0, 0.0])
    assert cam.image_size == (64, 48) and (cam.width, cam.height) == (64, 48)
    for array in (cam.K, cam.R, cam.t, cam.dist):
        assert not array.flags.writeable


def test_camera_does_not_alias_callers_translation() -> None:
    t = np.array([0.0, 0.0, 1000.0])
    cam = Camera(K=K_PLAIN.copy(), R=np.eye(3), t=t, image_size=(640, 480))
    before, _ = cam.project([100.0, 0.0, 0.0])
    t[2] = 2000.0  # the caller reuses its own buffer
    after, _ = cam.project([100.0, 0.0, 0.0])
    np.testing.assert_array_equal(cam.t, [0.0, 0.0, 1000.0])
    np.testing.assert_array_equal(after, before)


def test_camera_leaves_callers_arrays_writeable() -> None:
    K = K_PLAIN.copy()
    R = np.eye(3)
    Camera(K=K, R=R, t=np.zeros(3), image_size=(640, 480))
    assert K.flags.writeable and R.flags.writeable


def test_two_cameras_can_be_compared() -> None:
    a = Camera(**_kwargs(K=K_PLAIN.copy()))
    b = Camera(**_kwargs(K=K_PLAIN.copy(), t=np.array([0.0, 0.0, 5.0])))
    assert (a == b) is False


# ----------------------------------------------------------------------------- rays


@pytest.mark.parametrize("skew", [0.0, 2.5])
def test_ray_directions_point_at_the_projected_point(skew: float) -> None:
    rng = np.random.default_rng(4)
    K = K_PLAIN.copy()
    K[0, 1] = skew
    cam = rotated_camera(dist=np.zeros(5), K=K)
    world = points_in_front(cam, 200, rng)
    uv, _ = cam.project(world)
    rays = cam.ray_directions(uv)
    expected = world - cam.centre_world
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(rays, expected, atol=1e-9)
    assert cam.ray_directions(uv.reshape(10, 20, 2)).shape == (10, 20, 3)


def test_ray_direction_of_principal_point_is_optical_axis() -> None:
    cam = rotated_camera(dist=np.zeros(5))
    np.testing.assert_allclose(cam.ray_directions([320.0, 240.0]), cam.R[2], atol=1e-12)


def test_as_json_is_what_a_sidecar_holds_and_reads_back() -> None:
    K = np.array([[800.0, 0.5, 320.0], [0.0, 790.0, 240.0], [0.0, 0.0, 1.0]])
    cam = Camera(K, np.eye(3), np.array([1.0, -2.0, 3000.0]), (640, 480), np.full(5, 0.01))
    data = cam.as_json()
    assert list(data) == ["image_size", "K", "dist", "R", "t"]
    assert data["image_size"] == [640, 480] and all(type(v) is int for v in data["image_size"])
    assert data["K"] == K.tolist() and data["t"] == [1.0, -2.0, 3000.0]
    back = Camera.from_calibration(**data)
    for name in ("K", "R", "t", "dist"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cam, name))
    assert back.image_size == cam.image_size


# ----------------------------------------------------------------------------- jacobian


def test_projection_jacobian_exact_values_without_distortion() -> None:
    cam = rotated_camera(dist=np.zeros(5))
    rng = np.random.default_rng(3)
    points = points_in_front(cam, 20, rng)
    x, y, z = cam.world_to_camera(points).T
    fx, fy = cam.K[0, 0], cam.K[1, 1]
    in_camera = np.zeros((20, 2, 3))
    in_camera[:, 0, 0] = fx / z
    in_camera[:, 0, 2] = -fx * x / z**2
    in_camera[:, 1, 1] = fy / z
    in_camera[:, 1, 2] = -fy * y / z**2
    expected = in_camera @ cam.R  # d(cam)/d(world) = R
    np.testing.assert_allclose(cam.projection_jacobian(points), expected, rtol=1e-5, atol=1e-9)


def test_projection_jacobian_predicts_small_steps_with_distortion() -> None:
    cam = rotated_camera()
    rng = np.random.default_rng(4)
    points = points_in_front(cam, 50, rng)
    steps = rng.normal(0.0, 0.5, (50, 3))  # half a millimetre
    moved = cam.project(points + steps)[0] - cam.project(points)[0]
    predicted = np.einsum("mij,mj->mi", cam.projection_jacobian(points), steps)
    np.testing.assert_allclose(predicted, moved, atol=2e-3)  # second order: ~(step / Z)^2 fx


def test_projection_jacobian_keeps_the_batch_shape_and_is_nan_behind() -> None:
    cam = rotated_camera()
    points = points_in_front(cam, 6, np.random.default_rng(5)).reshape(2, 3, 3)
    assert cam.projection_jacobian(points).shape == (2, 3, 2, 3)
    behind = cam.camera_to_world(np.array([[0.0, 0.0, -100.0], [0.0, 0.0, MIN_DEPTH_MM + 0.5]]))
    assert np.isnan(cam.projection_jacobian(behind)).all()
    with pytest.raises(ValueError, match="step must be > 0"):
        cam.projection_jacobian(points, step=0.0)
