"""QR pipeline (fusion paper Eq. 2–4, 11): hand-computed equations, decoding of rendered codes at the
distances
and angles the camera sees them, pose from a decoded landmark, detection time."""

from __future__ import annotations

import time

import numpy as np
import pytest

from hybridloc_cli.features.qr import (
    CameraExtrinsics,
    CameraIntrinsics,
    bearing_range,
    detect_qr,
    heading_from_motion,
    observation_angle,
    observe_qr,
    pixel_to_camera,
    robot_position_from_qr,
)
from hybridloc_cli.simulation.indoor_camera import RGBDRenderer, qr_symbol
from hybridloc_cli.simulation.indoor_world import ubot_lab

K = CameraIntrinsics()
EXT = CameraExtrinsics()


def test_eq3_pixel_to_camera_by_hand():
    # X = (u − p_x)·d / f_x, Y = (v − p_y)·d / f_y, Z = d with the paper's Astra intrinsics
    p = pixel_to_camera(400.0, 300.0, 2.0, K)
    assert p == pytest.approx([(400 - 314.5) * 2 / 570.34, (300 - 235.5) * 2 / 570.34, 2.0], abs=1e-12)
    assert p == pytest.approx([0.299821, 0.226181, 2.0], abs=1e-6)
    # the principal point maps onto the optical axis
    assert pixel_to_camera(314.5, 235.5, 3.0, K) == pytest.approx([0.0, 0.0, 3.0])


def test_eq4_observation_angle_by_hand():
    assert observation_angle([0.0, 0.0, 2.0]) == pytest.approx(0.0, abs=1e-12)
    assert observation_angle([1.0, 0.0, 1.0]) == pytest.approx(np.pi / 4)
    assert observation_angle([0.0, -3.0, np.sqrt(3.0)]) == pytest.approx(np.pi / 3)
    # unsigned: left and right give the same angle
    assert observation_angle([-1.0, 0.0, 1.0]) == pytest.approx(observation_angle([1.0, 0.0, 1.0]))
    # C and O other than the defaults: the angle at C between CQ and CO
    assert observation_angle([2.0, 1.0, 0.0], c=[1.0, 0.0, 0.0], o=[1.0, 5.0, 0.0]) == pytest.approx(
        np.pi / 4
    )


def test_eq2_camera_to_robot_and_back():
    # forward-looking camera 0.12 m ahead, 0.15 m above the LiDAR: the optical axis is the robot's x axis
    p_c = np.array([[0.0, 0.0, 2.0], [0.5, 0.0, 1.0], [0.0, 0.3, 1.0]])
    p_l = EXT.camera_to_robot(p_c)
    assert p_l[0] == pytest.approx([2.12, 0.0, 0.15])
    assert p_l[1] == pytest.approx([1.12, -0.5, 0.15])  # camera x (right) is the robot's −y
    assert p_l[2] == pytest.approx([1.12, 0.0, -0.15])  # camera y (down) is the robot's −z
    assert EXT.robot_to_camera(p_l) == pytest.approx(p_c)
    with pytest.raises(ValueError, match="orthonormal"):
        CameraExtrinsics(psi=np.ones((3, 3)))


def test_eq11_recovers_the_robot_position():
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, y, th = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi)
        # code 2 m ahead, slightly left, 0.3 m above the camera, seen in the camera frame
        q_l = np.array([2.0, rng.uniform(-0.5, 0.5), 0.45])
        q_c = EXT.robot_to_camera(q_l)
        c, s = np.cos(th), np.sin(th)
        q_map = np.array([x + c * q_l[0] - s * q_l[1], y + s * q_l[0] + c * q_l[1]])
        bearing, rng_h, _ = bearing_range(q_c, EXT)
        p = robot_position_from_qr(q_map, float(rng_h), float(bearing), th, EXT)
        assert p == pytest.approx([x, y], abs=1e-9)
    # Eq. 11c on a straight move
    assert heading_from_motion([1.0, 1.0], [0.0, 0.0]) == pytest.approx(np.pi / 4)


def test_symbol_decodes_flat():
    sym = qr_symbol("QR7")
    img = np.full((480, 640), 200, np.uint8)
    img[140 : 140 + sym.shape[0], 220 : 220 + sym.shape[1]] = sym
    det = detect_qr(img)
    assert [d.text for d in det] == ["QR7"]
    assert det[0].centre == pytest.approx([220 + sym.shape[1] / 2, 140 + sym.shape[0] / 2], abs=1.5)


@pytest.fixture(scope="module")
def renderer():
    world = ubot_lab()
    return world, RGBDRenderer(world, K, EXT)


@pytest.mark.parametrize("distance", [0.8, 1.3, 1.8, 2.3])
@pytest.mark.parametrize("yaw_off_deg", [-15.0, 0.0, 15.0])
def test_rendered_code_decodes_and_gives_the_pose(renderer, distance, yaw_off_deg):
    """The camera sees QR1 (north wall) from the distances of the round trips (0.8–2.3 m) and the headings
    of the rotation phase; the decoded code gives the position within a few cm (Eq. 3, 4, 2, 11)."""
    world, r = renderer
    q = world.landmarks.qr_by_id["QR1"]
    th = np.pi / 2 + np.deg2rad(yaw_off_deg)
    # robot placed so that the camera is `distance` in front of the code, the code centred
    cam = np.array([q.x, q.y - distance])
    pose = (cam[0] - 0.12 * np.cos(th), cam[1] - 0.12 * np.sin(th), th)
    view = r.render(pose, np.random.default_rng(3))
    obs = observe_qr(view.rgb, view.depth_m, K, EXT)
    assert [o.text for o in obs] == ["QR1"]
    o = obs[0]
    p = robot_position_from_qr((q.x, q.y), o.range_m, o.bearing, th, EXT)
    assert np.hypot(p[0] - pose[0], p[1] - pose[1]) < 0.03 + 0.01 * distance


def test_code_out_of_range_is_not_decoded(renderer):
    world, r = renderer
    q = world.landmarks.qr_by_id["QR1"]
    pose = (q.x - 0.12, q.y - 4.5, np.pi / 2)  # 4.4 m: under 2 px per module
    view = r.render(pose, np.random.default_rng(0))
    assert "QR1" in view.visible  # drawn ...
    # ... but not decodable by OpenCV's detector; zxing-cpp still reads it, and gives the position within 5 cm
    assert "QR1" not in [o.text for o in observe_qr(view.rgb, view.depth_m, K, EXT, backend="opencv")]
    far = {o.text: o for o in observe_qr(view.rgb, view.depth_m, K, EXT, backend="zxing")}
    assert "QR1" in far
    p = robot_position_from_qr((q.x, q.y), far["QR1"].range_m, far["QR1"].bearing, np.pi / 2, EXT)
    assert np.hypot(p[0] - pose[0], p[1] - pose[1]) < 0.05  # measured 6 mm


@pytest.mark.slow
def test_detection_of_640x480_views_is_not_pathological(renderer):
    """Every view is detected; the ≤ 30 ms target is measured by ``hybridloc bench`` (a benchmark, not a
    timed test) — here only a generous guard (measured 30–65 ms on this shared 2-core machine)."""
    world, r = renderer
    q = world.landmarks.qr_by_id["QR1"]
    views = [
        r.render((q.x - 0.12, q.y - d, np.pi / 2), np.random.default_rng(int(d * 10))).rgb
        for d in (1.0, 1.5, 2.0)
    ]
    detect_qr(views[0])  # warm-up
    times = []
    for _ in range(5):
        for img in views:
            t = time.perf_counter()
            assert detect_qr(img)
            times.append(time.perf_counter() - t)
    assert np.median(times) <= 0.5, f"median detection time {np.median(times) * 1e3:.1f} ms"


@pytest.mark.parametrize("distance", [0.8, 1.8, 2.3])
def test_zxing_and_opencv_decoders_agree(renderer, distance):
    """zxing-cpp (the default decoder, ~100× faster here) and OpenCV's detector (the reference) read the same
    code with the same corners, in the same order (top-left, top-right, bottom-right, bottom-left)."""
    world, r = renderer
    q = world.landmarks.qr_by_id["QR1"]
    for yaw_off in (-15.0, 0.0, 15.0):
        th = np.pi / 2 + np.deg2rad(yaw_off)
        cam = np.array([q.x, q.y - distance])
        img = r.render((cam[0] - 0.12 * np.cos(th), cam[1] - 0.12 * np.sin(th), th), np.random.default_rng(5)).rgb
        zx, cv = detect_qr(img, "zxing"), detect_qr(img, "opencv")
        assert [d.text for d in zx] == [d.text for d in cv] == ["QR1"]
        assert np.abs(zx[0].corners - cv[0].corners).max() < 2.5
        assert np.hypot(*(zx[0].centre - cv[0].centre)) < 1.5
    with pytest.raises(ValueError, match="QR backend 'pyzbar'"):
        detect_qr(img, "pyzbar")
