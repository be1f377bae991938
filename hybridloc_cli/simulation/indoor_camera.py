"""RGB-D rendering of an indoor world with its QR codes (fusion paper §2.1 camera: 640 × 480, f = 570.34 px,
principal point (314.5, 235.5), depth 0.6–8 m).

Rendering is a per-column ray cast (walls are vertical planes): for each image column the wall hit by the
column's horizontal ray gives the depth along the optical axis Z = distance · cos(column angle) of every wall
pixel of that column; rows above / below the wall's top / bottom see the ceiling / floor planes. The QR codes
(``qrcode`` package symbols) are drawn onto their wall planes with a true perspective homography
(``cv2.getPerspectiveTransform`` of the symbol's four corners → their projections, ``cv2.warpPerspective``),
when the code faces the camera and its centre is not occluded. The depth image is in metres along the optical
axis (``0`` = no reading: outside 0.6–8 m); its noise grows with Z² (σ = ``depth_noise_k`` · Z², structured
light).

The camera is assumed level (optical axis horizontal, no roll); the renderer uses the extrinsics' yaw and
position only.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..features.qr import CameraExtrinsics, CameraIntrinsics
from ..maps.landmarks import QRLandmark
from .indoor_world import IndoorWorld, cast_rays


@lru_cache(maxsize=64)
def qr_symbol(text: str, px_per_module: int = 8, border: int = 2) -> np.ndarray:
    """The QR symbol of ``text`` (``qrcode`` package, error correction M) as a (S, S) uint8 image, black
    modules 0, white 255, quiet zone of ``border`` modules included."""
    import qrcode

    q = qrcode.QRCode(border=border, box_size=1, error_correction=qrcode.constants.ERROR_CORRECT_M)
    q.add_data(text)
    q.make(fit=True)
    m = np.array(q.get_matrix(), dtype=bool)
    img = np.where(m, 0, 255).astype(np.uint8)
    return np.kron(img, np.ones((px_per_module, px_per_module), dtype=np.uint8))


@dataclass(frozen=True)
class RenderedView:
    """One RGB-D frame: ``rgb`` (H, W, 3) uint8 BGR, ``depth_m`` (H, W) float32 (m, 0 = invalid),
    ``visible`` ids of the codes drawn with their projected corners (4, 2) px and centre depth (m)."""

    rgb: np.ndarray
    depth_m: np.ndarray
    visible: dict[str, tuple[np.ndarray, float]]


def qr_corners_world(q: QRLandmark) -> np.ndarray:
    """(4, 3) corners of a code in the map frame as printed: top-left, top-right, bottom-right, bottom-left
    seen from the front (a viewer looking along −normal)."""
    n = np.array([np.cos(q.normal), np.sin(q.normal)])
    right = np.array([-n[1], n[0]])  # a viewer looks along d = −n; its right is d rotated by −90°
    h = q.size_m / 2
    c = np.array([q.x, q.y])
    tl = np.r_[c - right * h, q.z + h]
    tr = np.r_[c + right * h, q.z + h]
    br = np.r_[c + right * h, q.z - h]
    bl = np.r_[c - right * h, q.z - h]
    return np.array([tl, tr, br, bl])


class RGBDRenderer:
    """Renders :class:`RenderedView` s of a world from robot poses.

    Parameters
    ----------
    world
        Floor plan with its QR codes.
    K, extrinsics
        Camera model; the LiDAR/robot frame's z = 0 is at ``lidar_height_m`` above the floor.
    """

    def __init__(
        self,
        world: IndoorWorld,
        K: CameraIntrinsics,
        extrinsics: CameraExtrinsics,
        lidar_height_m: float = 0.3,
        depth_noise_k: float = 1.5e-3,
    ) -> None:
        self.world = world
        self.K = K
        self.ext = extrinsics
        self.cam_height = lidar_height_m + float(extrinsics.delta[2])
        self.depth_noise_k = depth_noise_k
        u = np.arange(K.width) + 0.5 - 0.5  # pixel centres at integer coordinates (OpenCV convention)
        self._col_angle = -np.arctan((u - K.cx) / K.fx)  # CCW bearing of each column in the camera
        self._v = np.arange(K.height, dtype=float)
        # wall shades (BGR), deterministic per segment
        rng = np.random.default_rng(7)
        self._wall_colors = rng.integers(150, 215, size=(len(world.a1), 3)).astype(np.float32)
        self._symbols = {q.id: qr_symbol(q.id) for q in world.landmarks.qr}

    def camera_pose(self, pose) -> tuple[np.ndarray, float]:
        x, y, yaw = (float(v) for v in pose)
        c, s = np.cos(yaw), np.sin(yaw)
        d = self.ext.delta
        return np.array([x + c * d[0] - s * d[1], y + s * d[0] + c * d[1]]), yaw + self.ext.yaw_rad

    def project(self, pose, pts_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project map-frame points (N, 3) (z above the floor) → pixels (N, 2) and depth Z (N,) (m)."""
        cam_xy, cam_yaw = self.camera_pose(pose)
        rel = pts_world[:, :2] - cam_xy
        c, s = np.cos(cam_yaw), np.sin(cam_yaw)
        fwd = rel[:, 0] * c + rel[:, 1] * s
        left = -rel[:, 0] * s + rel[:, 1] * c
        up = pts_world[:, 2] - self.cam_height
        u = self.K.cx + self.K.fx * (-left) / fwd
        v = self.K.cy + self.K.fy * (-up) / fwd
        return np.stack([u, v], axis=1), fwd

    def render(
        self,
        pose,
        rng: np.random.Generator,
        qr_depth_bias_m: float = 0.0,
    ) -> RenderedView:
        """Render the view from robot (LiDAR) pose ``pose`` = (x, y, yaw).

        ``qr_depth_bias_m``: extra depth error added on the codes' pixels (the paper's 0–40 mm view-dependent
        depth error of §5.2, injected at the malfunction location).
        """
        import cv2

        K = self.K
        h, w = K.height, K.width
        cam_xy, cam_yaw = self.camera_pose(pose)
        ang = cam_yaw + self._col_angle
        dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        dist, seg = cast_rays(cam_xy, dirs, self.world.a1, self.world.a2, max_range=50.0)
        zc = dist * np.cos(self._col_angle)  # depth along the optical axis of each column's wall
        zc = np.where(np.isfinite(zc), zc, 1e3)
        top = K.cy - K.fy * (self.world.wall_height_m - self.cam_height) / zc  # row of the wall's top
        bot = K.cy + K.fy * self.cam_height / zc  # row of the wall's foot
        vv = self._v[:, None]
        wall = (vv >= top[None, :]) & (vv <= bot[None, :])
        below = vv > bot[None, :]
        with np.errstate(divide="ignore"):
            z_floor = K.fy * self.cam_height / np.maximum(vv - K.cy, 1e-6)
            z_ceil = K.fy * (self.world.wall_height_m - self.cam_height) / np.maximum(K.cy - vv, 1e-6)
        depth = np.where(wall, zc[None, :], np.where(below, z_floor, z_ceil)).astype(np.float32)
        # colours: shaded walls, grey floor, light ceiling
        shade = np.clip(1.0 - 0.04 * zc, 0.55, 1.0)[None, :, None]
        wall_rgb = self._wall_colors[np.maximum(seg, 0)][None, :, :] * shade
        floor_rgb = np.array([95.0, 105.0, 115.0], dtype=np.float32)
        ceil_rgb = np.array([235.0, 235.0, 230.0], dtype=np.float32)
        img = np.where(wall[..., None], wall_rgb, np.where(below[..., None], floor_rgb, ceil_rgb))
        img = img.astype(np.uint8)

        visible: dict[str, tuple[np.ndarray, float]] = {}
        qr_mask_all = np.zeros((h, w), dtype=bool)
        for q in self.world.landmarks.qr:
            to_cam = cam_xy - np.array([q.x, q.y])
            n = np.array([np.cos(q.normal), np.sin(q.normal)])
            if to_cam @ n <= 0.05:  # seen from behind or edge-on
                continue
            corners = qr_corners_world(q)
            px, z = self.project(pose, corners)
            if np.any(z < 0.1):
                continue
            if (px[:, 0].max() < 0) or (px[:, 0].min() >= w) or (px[:, 1].max() < 0) or (px[:, 1].min() >= h):
                continue
            # occlusion: the wall hit along the bearing of the code's centre must be the code's wall
            dq = np.array([q.x, q.y]) - cam_xy
            rq = float(np.linalg.norm(dq))
            d_hit, _ = cast_rays(cam_xy, (dq / rq)[None, :], self.world.a1, self.world.a2)
            if d_hit[0] < rq - 0.02:
                continue
            sym = self._symbols[q.id]
            s = sym.shape[0]
            src = np.array([[0, 0], [s, 0], [s, s], [0, s]], dtype=np.float32) - 0.5
            H = cv2.getPerspectiveTransform(src, px.astype(np.float32))
            warped = cv2.warpPerspective(sym, H, (w, h), flags=cv2.INTER_AREA, borderValue=0)
            mask = cv2.warpPerspective(np.full_like(sym, 255), H, (w, h), flags=cv2.INTER_AREA, borderValue=0)
            alpha = (mask.astype(np.float32) / 255.0)[..., None]
            img = (img * (1.0 - alpha) + warped[..., None].astype(np.float32) * alpha).astype(np.uint8)
            m = mask > 127
            qr_mask_all |= m
            zq = float(self.project(pose, np.array([[q.x, q.y, q.z]]))[1][0])
            visible[q.id] = (px, zq)

        # depth noise ∝ Z², spatially correlated over 8 × 8 px blocks (structured-light depth is blocky),
        # bias on the codes, quantisation to 1 mm, validity range
        coarse = rng.normal(0.0, 1.0, (h // 8 + 1, w // 8 + 1)).astype(np.float32)
        noise = cv2.resize(coarse, (w + 8, h + 8), interpolation=cv2.INTER_LINEAR)[:h, :w]
        depth = depth + noise * (self.depth_noise_k * depth**2)
        if qr_depth_bias_m:
            depth[qr_mask_all] += np.float32(qr_depth_bias_m)
        depth = np.round(depth * 1000.0) / 1000.0
        depth[(depth < K.depth_min_m) | (depth > K.depth_max_m)] = 0.0
        # optics: a slight blur (no per-pixel noise, so that the PNGs stay small)
        img = cv2.GaussianBlur(img, (3, 3), 0.6)
        return RenderedView(img, depth.astype(np.float32), visible)

    def landmark_in_view(self, pose, qr_id: str, min_width_px: float = 45.0, margin_px: float = 20.0) -> bool:
        """True when the code ``qr_id`` is fully inside the image (with margin), faces the camera, is
        unoccluded, within the depth range and at least ``min_width_px`` wide: what 'a landmark is found'
        means for the rotate-until-found protocol."""
        q = self.world.landmarks.qr_by_id[qr_id]
        cam_xy, _ = self.camera_pose(pose)
        n = np.array([np.cos(q.normal), np.sin(q.normal)])
        if (cam_xy - np.array([q.x, q.y])) @ n <= 0.1:
            return False
        px, z = self.project(pose, qr_corners_world(q))
        if np.any(z < self.K.depth_min_m) or np.any(z > self.K.depth_max_m):
            return False
        if px[:, 0].min() < margin_px or px[:, 0].max() > self.K.width - margin_px:
            return False
        if px[:, 1].min() < margin_px or px[:, 1].max() > self.K.height - margin_px:
            return False
        if np.linalg.norm(px[1] - px[0]) < min_width_px:
            return False
        dq = np.array([q.x, q.y]) - cam_xy
        rq = float(np.linalg.norm(dq))
        d_hit, _ = cast_rays(cam_xy, (dq / rq)[None, :], self.world.a1, self.world.a2)
        return bool(d_hit[0] >= rq - 0.02)


__all__ = ["RGBDRenderer", "RenderedView", "qr_symbol", "qr_corners_world"]
