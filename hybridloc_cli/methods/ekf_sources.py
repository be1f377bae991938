"""Indoor pose sources of the ``ekf`` (fusion paper §3.1–3.3, Algorithm 1): the RGB-D camera's QR landmarks
and the LiDAR corner the code points at.

:class:`QRCameraSource` (X_dCam of Eq. 12)
    Algorithm 1 lines 4–9: decode the codes of the frame's RGB image
    (:func:`~hybridloc_cli.features.qr.observe_qr`),
    read the depth at the centre pixel, Eq. 3 (camera frame), Eq. 4 (observation angle), Eq. 2 (camera →
    robot); then Eq. 11a–b with the landmark's known map position gives the robot position. The heading comes
    from the code's plane (``ekf.indoor.qr_heading = "plane"``: the depth at the code's four corners gives the
    wall normal in the robot frame, the landmark file gives it in the map), from Eq. 11c (``"motion"``: the
    direction between consecutive QR positions — undefined while the robot turns in place, the paper's own
    protocol) or from the prediction (``"state"``). Its covariance propagates the depth σ (``k·d²`` plus an
    allowance for view-dependent bias), the centre pixel's σ and the heading σ through Eq. 11.

:class:`QRCornerObserver` (X_Lidar of Eq. 12)
    Eq. 9: among the scan's corners (median filter, ABP, L-shapes: :mod:`hybridloc_cli.features.corners`) the
    one nearest to the decoded code's centre (Eq. 3 → robot frame) is the *relevant corner*; it is matched to
    the map corner nearest to that code's landmark and corrects the state through Eq. 10 (range, bearing and
    the L's orientation, the shared measurement model of :mod:`.ekf`). As in the paper there is no gate on
    this pair — a wrong corner (location C) is caught by the fusion switch. Frames without a decoded code fall
    back to the gated association of :class:`~hybridloc_cli.methods.ekf.CornerObserver`
    (``corner_fallback``).

Map corners are the corners of the occupancy walls (:func:`~hybridloc_cli.features.corners.map_corners`)
that lie
within ``landmark_snap_m`` of a corner of the landmark file; they take its (surveyed, Fig. 7) coordinates. The
other wall corners of the occupancy map (SLAM artefacts, furniture mapped as walls) are not used.
"""

from __future__ import annotations

import numpy as np

from ..config.methods import EKFConfig, EKFIndoorConfig
from ..features.corners import Corners, map_corners
from ..features.qr import (
    QRObservation,
    heading_from_motion,
    heading_from_plane,
    observe_qr,
    robot_position_from_qr,
)
from ..maps.landmarks import LandmarkMap, QRLandmark
from ..types import Frame, wrap_angle
from .ekf import CornerMeasurement, CornerObserver, PoseSource


def qr_pose_covariance(
    obs: QRObservation, heading: float, extrinsics, intrinsics, icfg: EKFIndoorConfig, yaw_sigma: float
) -> np.ndarray:
    """(3, 3) covariance of the Eq. 11 pose (x, y, yaw) from the σ of range, bearing and heading.

    ``p = q − r (cos(β + θ), sin(β + θ)) − R(θ) Δ_xy``: Jacobians ``∂p/∂r = −(cos, sin)(β + θ)``,
    ``∂p/∂β = r (sin, −cos)(β + θ)``, ``∂p/∂θ = ∂p/∂β − R'(θ) Δ_xy``.
    """
    r, b = obs.range_m, obs.bearing
    d = float(obs.q_c[2])
    sig_r = np.hypot(icfg.depth_sigma_k * d * d, icfg.depth_bias_sigma_m)
    sig_b = icfg.pixel_sigma_px / intrinsics.fx
    a = b + heading
    dr = -np.array([np.cos(a), np.sin(a)])
    db = r * np.array([np.sin(a), -np.cos(a)])
    c, s = np.cos(heading), np.sin(heading)
    dx, dy = extrinsics.delta[:2]
    dth = db - np.array([-s * dx - c * dy, c * dx - s * dy])
    J = np.column_stack([dr, db, dth])  # (2, 3) over (r, β, θ)
    S = np.diag([sig_r**2, sig_b**2, yaw_sigma**2])
    R = np.zeros((3, 3))
    R[:2, :2] = J @ S @ J.T
    R[:2, 2] = dth * yaw_sigma**2
    R[2, :2] = R[:2, 2]
    R[2, 2] = yaw_sigma**2
    return R


def _side_px(corners: np.ndarray) -> float:
    """Mean side length (px) of a detected code's (4, 2) corner quadrilateral."""
    return float(np.mean(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)))


class QRCameraSource(PoseSource):
    """The camera's QR-code pose of a frame (see the module docstring).

    ``prepare(frame)`` decodes the frame's image once (the corner observer needs the code before the
    correction); ``measure`` turns it into ``(z, R)`` in the filter's local frame.
    """

    name = "camera"

    def __init__(self, landmarks: LandmarkMap, origin: np.ndarray, icfg: EKFIndoorConfig) -> None:
        self.landmarks = landmarks
        self.origin = np.asarray(origin, dtype=float)
        self.icfg = icfg
        self.current: tuple[QRObservation, QRLandmark] | None = None
        self.camera = None
        self._frame = -1
        self._prev_xy: np.ndarray | None = None

    def prepare(self, frame: Frame) -> None:
        self._frame = frame.index
        self.current = None
        self.camera = None
        cam = frame.extras.get("camera")
        if cam is None or not self.icfg.use_camera:
            return
        obs = [
            o
            for o in observe_qr(cam.rgb(), cam.depth_m(), cam.intrinsics, cam.extrinsics, self.icfg.qr_backend)
            if o.text in self.landmarks.qr_by_id and _side_px(o.detection.corners) >= self.icfg.min_qr_side_px
        ]
        if not obs:
            return
        o = min(obs, key=lambda v: v.range_m)
        self.current = (o, self.landmarks.qr_by_id[o.text])
        self.camera = cam

    def measure(self, frame: Frame, state: np.ndarray, cov: np.ndarray):
        if frame.index != self._frame:
            self.prepare(frame)
        if self.current is None:
            self._prev_xy = None
            return None
        o, q = self.current
        ext, K = self.camera.extrinsics, self.camera.intrinsics
        q_xy = np.array([q.x, q.y]) - self.origin
        yaw_sigma = float(np.deg2rad(self.icfg.qr_yaw_sigma_deg))
        mode = self.icfg.qr_heading
        heading = float(state[2])
        if mode == "plane" and np.all(np.isfinite(o.corners_c)):
            heading = heading_from_plane(o.corners_c, q.normal, ext)
        elif mode == "motion":
            p_now = robot_position_from_qr(q_xy, o.range_m, o.bearing, float(state[2]), ext)
            if self._prev_xy is not None and np.hypot(*(p_now - self._prev_xy)) > 0.05:
                heading = heading_from_motion(p_now, self._prev_xy)
            else:
                yaw_sigma = float(np.sqrt(cov[2, 2])) + yaw_sigma
        else:  # "state" (or a plane without depth at its corners): heading carries the prediction's σ
            yaw_sigma = float(np.sqrt(max(cov[2, 2], 0.0))) + yaw_sigma
        xy = robot_position_from_qr(q_xy, o.range_m, o.bearing, heading, ext)
        self._prev_xy = xy
        z = np.array([xy[0], xy[1], wrap_angle(heading)])
        R = qr_pose_covariance(o, heading, ext, K, self.icfg, yaw_sigma)
        return z, R

    def code_in_sensor_frame(self) -> np.ndarray | None:
        """(2,) centre of the current code in the robot/LiDAR frame (Eq. 3 then Eq. 2), or None."""
        if self.current is None:
            return None
        o, _ = self.current
        return self.camera.extrinsics.camera_to_robot(o.q_c)[:2]


class QRCornerObserver(CornerObserver):
    """Eq. 9 association of the relevant corner (see the module docstring); otherwise the base class's gated
    association when ``corner_fallback``."""

    def __init__(
        self, *args, camera: QRCameraSource, landmark_corner_idx: dict[str, int], icfg, **kw
    ) -> None:
        super().__init__(*args, **kw)
        self.camera = camera
        self.landmark_corner_idx = landmark_corner_idx
        self.icfg = icfg
        self.last_mode = ""

    def measure(self, x: np.ndarray, P: np.ndarray, scan_corners: Corners) -> CornerMeasurement | None:
        self.last_mode = ""
        if not self.icfg.use_lidar or len(scan_corners) == 0:
            return None
        qc = self.camera.code_in_sensor_frame()
        if qc is not None:
            _, q = self.camera.current
            j = self.landmark_corner_idx.get(q.id)
            d = np.linalg.norm(scan_corners.xy - qc, axis=1)
            i = int(np.argmin(d))
            if j is not None and d[i] <= self.icfg.max_qr_corner_distance_m:
                zc = scan_corners.xy[i]
                z = [np.hypot(zc[0], zc[1]), np.arctan2(zc[1], zc[0])]
                if self.dim == 3:
                    z.append(float(scan_corners.bisector[i]))
                self.last_mode = "qr"
                return CornerMeasurement(np.array([[i, j]]), np.array([z]), self)
        if not self.icfg.corner_fallback:
            return None
        m = super().measure(x, P, scan_corners)
        if m is not None:
            self.last_mode = "gated"
        return m


def indoor_observer_and_sources(bmap, landmarks: LandmarkMap, origin: np.ndarray, cfg: EKFConfig):
    """(corner observer, [camera source]) for an indoor run: the map's wall corners (local frame, snapped to
    the landmark file's corners) and the QR source."""
    icfg = cfg.indoor
    a1 = bmap.facades.a1 - origin
    a2 = bmap.facades.a2 - origin
    mc, pairs = map_corners(a1, a2, np.deg2rad(cfg.min_corner_angle_deg))
    xy = mc.xy.copy()
    lm_xy = landmarks.corner_xy - origin
    if len(lm_xy) and len(xy):
        # the registered corners (Fig. 7): map corners that match a corner of the landmark file take its
        # surveyed coordinates; the others (SLAM artefacts, furniture mapped as walls) are not landmarks
        d = np.linalg.norm(xy[:, None, :] - lm_xy[None, :, :], axis=2)
        k = np.argmin(d, axis=1)
        snap = d[np.arange(len(xy)), k] <= icfg.landmark_snap_m
        xy[snap] = lm_xy[k[snap]]
        mc = Corners(xy[snap], mc.bisector[snap], mc.opening[snap], mc.convex[snap])
        pairs = pairs[snap]
        xy = mc.xy
    else:
        mc = Corners(xy, mc.bisector, mc.opening, mc.convex)
    # the relevant map corner of each code: the map corner nearest to the code's landmark corner
    idx: dict[str, int] = {}
    for q in landmarks.qr:
        ci = landmarks.nearest_corner((q.x, q.y))
        target = lm_xy[ci] if ci is not None else np.array([q.x, q.y]) - origin
        if len(xy):
            dd = np.linalg.norm(xy - target, axis=1)
            j = int(np.argmin(dd))
            if dd[j] <= max(icfg.landmark_snap_m, 0.3):
                idx[q.id] = j
    camera = QRCameraSource(landmarks, origin, icfg)
    normals = bmap.facades.normal
    observer = QRCornerObserver(
        mc,
        (a1, a2),
        normals[pairs[:, 0]] if len(pairs) else np.zeros((0, 2)),
        normals[pairs[:, 1]] if len(pairs) else np.zeros((0, 2)),
        cfg,
        pos_bound_m=bmap.facades.pos_bound_m,
        angle_bound_rad=bmap.facades.angle_bound_rad,
        camera=camera,
        landmark_corner_idx=idx,
        icfg=icfg,
    )
    return observer, [camera]


__all__ = ["QRCameraSource", "QRCornerObserver", "qr_pose_covariance", "indoor_observer_and_sources"]
