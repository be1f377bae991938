"""QR-code landmarks seen by an RGB-D camera (fusion paper §2.2, §3.1, §3.3): detection and decoding with
OpenCV, the centre pixel + depth → camera frame (Eq. 3), the observation angle (Eq. 4), the camera → LiDAR
transform (Eq. 2) and a robot pose from one decoded landmark (Eq. 11).

Frames
------
* Camera (optical) frame: x right, y down, z forward (m) — the frame of Eq. 3.
* LiDAR / robot frame: x forward, y left, z up (m); the pose hybridloc estimates is this frame's (DESIGN §4).
  ``CameraExtrinsics`` holds ψ (3 × 3) and Δ (3,) of Eq. 2: ``P_l = ψ · P_c + Δ``.

Choices where the paper is silent
---------------------------------
* Eq. 4 names C (camera position), O ("origin of the camera") and Q (the QR centre); we read it as the
angle at
  C between the ray to Q and the optical axis (O = a point on the optical axis), i.e. the bearing of the code.
  Eq. 4 is unsigned; Eq. 11 needs the sign, which we take from the horizontal camera coordinate: a code right
  of the optical axis (X_s > 0) has a negative (clockwise) bearing. :func:`observation_angle` returns the
  unsigned Eq. 4 value, :func:`bearing_range` the signed planar bearing and range after Eq. 2 (height
  omitted, as the paper does).
* Eq. 11 places the camera ``C_h`` ahead of the robot centre on its heading. With general extrinsics we use
the
  same relation with the full planar offset: ``p = q − R(θ)·(Δ_xy + r·(cos β, sin β))``, which is Eq. 11a–b
  when Δ = (C_h, 0, ·) and ψ maps the optical axis to the robot's x axis.
* Eq. 11c (heading from consecutive positions) fails while the robot rotates in place (the paper's own
  protocol); :func:`heading_from_plane` gives the heading from the code's plane instead (the depth at its four
  corners gives the wall normal in the robot frame, the landmark file gives it in the map). The EKF pose
  source uses the plane heading and keeps Eq. 11c available (``heading="motion"``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..types import wrap_angle


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics (px) and image / depth limits. Default: the paper's Orbbec Astra Pro (§2.1)."""

    fx: float = 570.34
    fy: float = 570.34
    cx: float = 314.5
    cy: float = 235.5
    width: int = 640
    height: int = 480
    depth_min_m: float = 0.6
    depth_max_m: float = 8.0

    @property
    def K(self) -> np.ndarray:
        """(3, 3) camera matrix of Eq. 1."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


# optical frame (x right, y down, z forward) → robot frame (x forward, y left, z up)
PSI_FORWARD = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class CameraExtrinsics:
    """Eq. 2: ``P_l = ψ · P_c + Δ``; ψ (3, 3) orthonormal, Δ (3,) m, camera in the LiDAR/robot frame."""

    psi: np.ndarray = field(default_factory=lambda: PSI_FORWARD.copy())
    delta: np.ndarray = field(default_factory=lambda: np.array([0.12, 0.0, 0.15]))

    def __post_init__(self) -> None:
        psi = np.asarray(self.psi, dtype=float)
        if psi.shape != (3, 3) or not np.allclose(psi @ psi.T, np.eye(3), atol=1e-6):
            raise ValueError("CameraExtrinsics.psi: expected an orthonormal 3 × 3 matrix")
        object.__setattr__(self, "psi", psi)
        object.__setattr__(self, "delta", np.asarray(self.delta, dtype=float).reshape(3))

    def camera_to_robot(self, p_c) -> np.ndarray:
        """Eq. 2 on points (..., 3) of the camera frame → robot/LiDAR frame (m)."""
        return np.asarray(p_c, dtype=float) @ self.psi.T + self.delta

    def robot_to_camera(self, p_l) -> np.ndarray:
        """Inverse of Eq. 2: points (..., 3) of the robot frame → camera frame (m)."""
        return (np.asarray(p_l, dtype=float) - self.delta) @ self.psi

    @property
    def yaw_rad(self) -> float:
        """Heading of the optical axis in the robot frame (rad)."""
        z = self.psi[:, 2]
        return float(np.arctan2(z[1], z[0]))


@dataclass(frozen=True)
class QRDetection:
    """One decoded QR code: ``text``; ``corners`` (4, 2) px (OpenCV order: the symbol's top-left, top-right,
    bottom-right, bottom-left); ``centre`` (2,) px (intersection of the diagonals)."""

    text: str
    corners: np.ndarray
    centre: np.ndarray


def _diagonal_centre(c: np.ndarray) -> np.ndarray:
    p0, p1, p2, p3 = c
    d1, d2 = p2 - p0, p3 - p1
    a = np.array([d1, -d2]).T
    try:
        t = np.linalg.solve(a, p1 - p0)[0]
        return p0 + t * d1
    except np.linalg.LinAlgError:
        return c.mean(axis=0)


#: QR decoders :func:`detect_qr` can use
QR_BACKENDS = ("zxing", "opencv")


def detect_qr(image: np.ndarray, backend: str = "zxing") -> list[QRDetection]:
    """Detect and decode QR codes in an image.

    Parameters
    ----------
    image
        (H, W) uint8 grey or (H, W, 3) uint8 BGR.
    backend
        ``zxing`` (default: zxing-cpp's ``read_barcodes`` restricted to QR codes; measured 0.7 ms median per
        rendered 640 × 480 ubot-lab view against 98 ms for OpenCV on the same loaded machine, the same 36 of 36
        views decoded) or ``opencv`` (``cv2.QRCodeDetector``: ``detectAndDecodeMulti``, and when it finds none
        the single-code ``detectAndDecode``, more sensitive to small codes; kept as the reference).

    Returns
    -------
    list of QRDetection
        Decoded codes (codes found but not decoded are left out); corners in the symbol's order top-left,
        top-right, bottom-right, bottom-left (both backends), pixels (u right, v down).

    Raises
    ------
    ValueError
        An unknown backend.
    """
    import cv2

    if backend not in QR_BACKENDS:
        raise ValueError(f"QR backend {backend!r}: expected one of {', '.join(QR_BACKENDS)}")
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    out: list[QRDetection] = []
    if backend == "zxing":
        import zxingcpp

        for b in zxingcpp.read_barcodes(np.ascontiguousarray(grey), formats=zxingcpp.BarcodeFormat.QRCode):
            if b.valid and b.text:
                q = b.position
                c = np.array(
                    [[p.x, p.y] for p in (q.top_left, q.top_right, q.bottom_right, q.bottom_left)], dtype=float
                )
                out.append(QRDetection(str(b.text), c, _diagonal_centre(c)))
        return out
    # a fresh detector per image (construction costs ~5 µs): no module-level state
    det = cv2.QRCodeDetector()
    ok, texts, pts, _ = det.detectAndDecodeMulti(grey)
    if ok and pts is not None:
        for text, c in zip(texts, pts, strict=False):
            if text:
                c = np.asarray(c, dtype=float).reshape(4, 2)
                out.append(QRDetection(str(text), c, _diagonal_centre(c)))
    if not out:
        text, c, _ = det.detectAndDecode(grey)
        if text and c is not None:
            c = np.asarray(c, dtype=float).reshape(4, 2)
            out.append(QRDetection(str(text), c, _diagonal_centre(c)))
    return out


def pixel_to_camera(u, v, depth, K: CameraIntrinsics) -> np.ndarray:
    """Eq. 3: pixel (u, v) with depth d(u, v) (m, along the optical axis) → (…, 3) point in the camera frame.

    ``X_s = (u − p_x)·d / f_x``, ``Y_s = (v − p_y)·d / f_y``, ``Z_s = d``.
    """
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    d = np.asarray(depth, dtype=float)
    return np.stack([(u - K.cx) * d / K.fx, (v - K.cy) * d / K.fy, d], axis=-1)


def observation_angle(q, c=(0.0, 0.0, 0.0), o=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Eq. 4: ``θ_c = arccos(CQ·CO / (‖CQ‖ ‖CO‖))`` — the unsigned angle (rad) at C between the rays to Q and
    to O. Defaults: C = the camera centre, O = a point on the optical axis, so θ_c is the angle between the
    optical axis and the code's centre Q (…, 3) in the camera frame."""
    q = np.asarray(q, dtype=float)
    cq = q - np.asarray(c, dtype=float)
    co = np.asarray(o, dtype=float) - np.asarray(c, dtype=float)
    cosang = (cq @ co) / (np.linalg.norm(cq, axis=-1) * np.linalg.norm(co))
    return np.arccos(np.clip(cosang, -1.0, 1.0))


def bearing_range(q_c, extrinsics: CameraExtrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed planar bearing and range of camera-frame points (…, 3), measured from the camera's position in
    the robot frame.

    Returns
    -------
    (bearing rad relative to the robot's x axis, range m in the horizontal plane, robot-frame points (…, 3))
    """
    p_l = extrinsics.camera_to_robot(q_c)
    rel = p_l[..., :2] - extrinsics.delta[:2]
    return np.arctan2(rel[..., 1], rel[..., 0]), np.hypot(rel[..., 0], rel[..., 1]), p_l


def robot_position_from_qr(
    qr_xy, r_q: float, theta_c: float, theta_k: float, extrinsics: CameraExtrinsics
) -> np.ndarray:
    """Eq. 11a–b generalised to a planar camera offset: robot (LiDAR) position (2,) in the map frame.

    ``x̃ = x_Q − r_Q cos(θ_c + θ_k) − C_x cos θ_k + C_y sin θ_k`` and
    ``ỹ = y_Q − r_Q sin(θ_c + θ_k) − C_x sin θ_k − C_y cos θ_k`` with (C_x, C_y) = Δ_xy (Eq. 11 has C_y = 0,
    C_x = C_h). ``θ_c``: signed bearing of the code from the camera (rad, robot frame), ``θ_k``: robot
    heading.
    """
    qx, qy = float(qr_xy[0]), float(qr_xy[1])
    cx, cy = float(extrinsics.delta[0]), float(extrinsics.delta[1])
    c, s = np.cos(theta_k), np.sin(theta_k)
    x = qx - r_q * np.cos(theta_c + theta_k) - (cx * c - cy * s)
    y = qy - r_q * np.sin(theta_c + theta_k) - (cx * s + cy * c)
    return np.array([x, y])


def heading_from_motion(p_k, p_km1) -> float:
    """Eq. 11c: ``θ̃_k = atan2(ỹ_k − ỹ_{k−1}, x̃_k − x̃_{k−1})`` (rad); meaningful only while translating."""
    return float(np.arctan2(p_k[1] - p_km1[1], p_k[0] - p_km1[0]))


def heading_from_plane(corners_c: np.ndarray, wall_normal_map: float, extrinsics: CameraExtrinsics) -> float:
    """Robot heading (rad) from the code's plane: the horizontal normal of the plane through the code's
    corners (4, 3) in the camera frame, expressed in the robot frame (pointing back at the camera), must equal
    the landmark's wall normal in the map frame after rotation by the heading."""
    p = extrinsics.camera_to_robot(corners_c)[:, :2]
    # horizontal direction of the code's top edge and bottom edge (left → right as printed)
    along = (p[1] - p[0]) + (p[2] - p[3])
    n = np.array([along[1], -along[0]])  # rotate −90°: the normal on the viewer's side for a left→right edge
    if n @ (extrinsics.delta[:2] - p.mean(axis=0)) < 0:
        n = -n
    return float(wrap_angle(wall_normal_map - np.arctan2(n[1], n[0])))


def depth_at(depth_m: np.ndarray, uv, radius_px: int = 2) -> float:
    """Median of the valid depths (m, > 0) in a (2r+1)² window around pixel ``uv``; ``nan`` when none."""
    h, w = depth_m.shape
    u, v = int(round(float(uv[0]))), int(round(float(uv[1])))
    win = depth_m[
        max(v - radius_px, 0) : min(v + radius_px + 1, h), max(u - radius_px, 0) : min(u + radius_px + 1, w)
    ]
    ok = win[np.isfinite(win) & (win > 0)]
    return float(np.median(ok)) if ok.size else float("nan")


@dataclass(frozen=True)
class QRObservation:
    """A decoded code turned into geometry: ``q_c`` (3,) its centre in the camera frame (Eq. 3), ``theta_c``
    the unsigned Eq. 4 angle, ``bearing``/``range_m`` the signed planar bearing and range from the camera
    in the
    robot frame, ``corners_c`` (4, 3) the corners in the camera frame (``nan`` where depth is missing)."""

    text: str
    detection: QRDetection
    q_c: np.ndarray
    theta_c: float
    bearing: float
    range_m: float
    corners_c: np.ndarray


def observe_qr(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    K: CameraIntrinsics,
    extrinsics: CameraExtrinsics,
    backend: str = "zxing",
) -> list[QRObservation]:
    """Algorithm 1 lines 4–9: detect the codes (:func:`detect_qr` with ``backend``), read d(u, v) at each
    centre, Eq. 3 and Eq. 4.

    ``depth_m`` (H, W) float depth along the optical axis (m, 0 / nan = invalid), registered to ``rgb``.
    Codes whose centre depth is invalid or outside [depth_min, depth_max] are dropped.
    """
    out: list[QRObservation] = []
    for det in detect_qr(rgb, backend):
        d = depth_at(depth_m, det.centre)
        if not (K.depth_min_m <= d <= K.depth_max_m):
            continue
        q_c = pixel_to_camera(det.centre[0], det.centre[1], d, K)
        # corners: sample depth slightly inside the code (edges may fall off the wall at oblique views)
        inner = det.corners + 0.15 * (det.centre - det.corners)
        dc = np.array([depth_at(depth_m, p) for p in inner])
        corners_c = pixel_to_camera(inner[:, 0], inner[:, 1], dc, K)
        bearing, rng, _ = bearing_range(q_c, extrinsics)
        out.append(
            QRObservation(
                det.text, det, q_c, float(observation_angle(q_c)), float(bearing), float(rng), corners_c
            )
        )
    return out


__all__ = [
    "CameraIntrinsics",
    "CameraExtrinsics",
    "PSI_FORWARD",
    "QRDetection",
    "QRObservation",
    "detect_qr",
    "QR_BACKENDS",
    "pixel_to_camera",
    "observation_angle",
    "bearing_range",
    "robot_position_from_qr",
    "heading_from_motion",
    "heading_from_plane",
    "depth_at",
    "observe_qr",
]
