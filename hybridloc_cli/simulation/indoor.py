"""``simulate-indoor``: a differential-drive robot with wheel encoders, an IMU, an RPLIDAR-like 2D LiDAR
and an
RGB-D camera in an indoor floor plan, following the fusion paper's test protocol (§5.1).

Protocol (per test location, in route order, driving between them)
-----------------------------------------------------------------
1. ``rotate``: turn in place (ω drawn in 0.3–0.8 rad/s) until the location's QR code is found by the camera
   (fully in view, facing it, ≥ 45 px wide), then ``align``: keep turning until the robot faces ±Y.
2. ``pause`` 1 s (the robot "stops when it finds any landmark and returns the estimated pose").
3. ``repeats`` × round trips along ±Y: +1 m and back, −2 m and back (driving forward / in reverse, heading
   kept), with 0.5 s pauses.
4. ``transit`` to the next location along the scenario's waypoints (turn, drive).

Sensors
-------
* Encoders: 4096 pulses / revolution, wheel radius 0.0825 m, wheel base 0.36 m; per 10 ms step each wheel's
  rotation is scaled by a fixed calibration error (left +0.4 %, right −0.3 %) and a white slip factor
  (σ = 3 %); cumulative tick counts are floored to whole pulses.
* IMU: yaw rate = truth + bias (0.004 rad/s initial, random walk 2·10⁻⁴ rad/s/√s) + white noise
  (σ = 0.01 rad/s per 10 ms sample); frames carry the mean rate over the frame interval and its integral.
* LiDAR (``sensors.PROFILES["rplidar"]``): 360 beams, 1°, 0.15–16 m; range noise N(0, 1 cm) clipped to the
  profile's ``range_bound_m``, beam azimuth jitter within ``azimuth_bound_deg``, 1 % outliers (uniform
  shorter range), 0.5 % dropouts (``inf``). The head turns at ``lidar_rate_hz`` (10 Hz): beam i is cast from
  the pose the robot has i/360 of a sweep after the frame's time (motion skew, as an RPLIDAR without
  de-skewing delivers it); ``lidar_rate_hz = 0`` casts every beam from the frame's pose.
* RGB-D camera (:mod:`.indoor_camera`), every ``camera_every``-th frame.
* Malfunction at ``malfunction_location`` (default C, the paper's Fig. 11): the codes' depth is off by up to
  40 mm depending on the viewing angle, and clutter against the wall between the code and its corner (a cart,
  seen by the LiDAR only) comes and goes (toggling on average every 2 s), adding corners closer to the code
  than the true corner (§5.2), which Eq. 9 then selects.

Output directory
----------------
``scenario.yaml`` (``format: hybridloc-indoor-scenario``, every parameter and the seed), ``map.yaml`` +
``map.pgm`` (published occupancy grid, 0.05 m), ``landmarks.yaml`` (QR codes and corners, Fig. 7),
``frames.csv`` (truth, location, phase, encoder ticks, IMU, priors, image file names),
``lidar/ranges.npy`` (N, 360) float32 and ``lidar/angles.npy`` (360,), ``camera/rgb/NNNNNN.png``,
``camera/depth/NNNNNN.png`` (uint16, mm, 0 = invalid), ``truth.csv``.
"""

from __future__ import annotations

import csv
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..errors import ConfigError
from ..features.qr import CameraExtrinsics, CameraIntrinsics
from ..geometry.se2 import compose
from ..maps.landmarks import write_landmarks
from ..maps.occupancy import rasterize_segments, write_ros_map
from ..sensors import get_profile
from ..types import wrap_angle
from .indoor_camera import RGBDRenderer
from .indoor_world import IndoorWorld, cast_rays, get_world, on_glass

log = logging.getLogger(__name__)

SCENARIO_FORMAT = "hybridloc-indoor-scenario"
#: turn rate of the transits' in-place turns (rad/s)
TRANSIT_OMEGA_RAD_S = 0.6
#: the Gaussian terms of the odometry error model are bounded at this many standard deviations
ODOMETRY_BOUND_SIGMAS = 5.0
#: the declared odometry bounds are this factor above the terms' sum (:func:`odometry_bounds`)
ODOMETRY_BOUND_MARGIN = 1.25


@dataclass(frozen=True)
class RobotParams:
    wheel_radius_m: float = 0.0825
    wheel_base_m: float = 0.36
    ticks_per_rev: int = 4096
    scale_error_left: float = 0.004
    scale_error_right: float = -0.003
    slip_sigma: float = 0.03
    speed_m_s: float = 0.3
    radius_m: float = 0.2


@dataclass(frozen=True)
class ImuParams:
    bias_rad_s: float = 0.004
    bias_walk_rad_s_sqrt_s: float = 2e-4
    noise_rad_s: float = 0.01


@dataclass(frozen=True)
class IndoorSimConfig:
    """Every parameter of ``simulate-indoor`` (written to ``scenario.yaml``)."""

    scenario: str = "ubot-lab"
    seed: int = 0
    locations: tuple[str, ...] = ("A", "B", "C", "D")
    repeats: int = 5
    trip_plus_m: float = 1.0
    trip_minus_m: float = 2.0
    rate_hz: float = 5.0
    camera_every: int = 1
    sim_dt_s: float = 0.01
    omega_min: float = 0.3
    omega_max: float = 0.8
    map_resolution_m: float = 0.05
    map_pos_bound_m: float = 0.05
    map_angle_bound_deg: float = 1.0
    map_source: str = "exact"
    slam_pos_error_m: float = 0.02
    slam_yaw_error_deg: float = 0.3
    mapping_spacing_m: float = 0.5
    prior_pos_radius_m: float = 0.5
    prior_yaw_radius_deg: float = 10.0
    lidar_range_sigma_m: float = 0.01
    lidar_rate_hz: float = 10.0
    lidar_outlier_prob: float = 0.01
    lidar_dropout_prob: float = 0.005
    malfunction_location: str | None = "C"
    depth_error_max_m: float = 0.04
    spurious_burst_prob: float = 0.5
    # error sources of real robots (docs/indoor.md "Realism"); ``clean()`` turns them all off
    lidar_time_offset_s: float = 0.02
    camera_time_offset_s: float = 0.03
    lidar_mount_error: tuple[float, float, float] = (0.01, -0.005, 0.5)
    people: int = 2
    people_speed_m_s: float = 0.8
    people_leg_radius_m: float = 0.06
    people_leg_spacing_m: float = 0.25
    glass_return_deg: float = 20.0
    robot: RobotParams = field(default_factory=RobotParams)
    imu: ImuParams = field(default_factory=ImuParams)

    def clean(self) -> IndoorSimConfig:
        """This configuration without the real-robot error sources: no time offsets, an exact laser mount, no
        people, and glass that reflects like a wall (the simulator before they were added)."""
        from dataclasses import replace

        return replace(self, lidar_time_offset_s=0.0, camera_time_offset_s=0.0, lidar_mount_error=(0.0, 0.0, 0.0),
                       people=0, glass_return_deg=90.0)


# ------------------------------------------------------------------------------------------------------
# trajectory
# ------------------------------------------------------------------------------------------------------
@dataclass
class _Trace:
    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    yaw: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    w: list[float] = field(default_factory=list)
    loc: list[str] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)


class _Driver:
    """Integrates unicycle commands at ``dt`` and records the true trajectory."""

    def __init__(self, pose, dt: float) -> None:
        self.x, self.y, self.yaw = (float(v) for v in pose)
        self.t = 0.0
        self.dt = dt
        self.trace = _Trace()

    def step(self, v: float, w: float, loc: str, phase: str) -> None:
        tr = self.trace
        tr.t.append(self.t)
        tr.x.append(self.x)
        tr.y.append(self.y)
        tr.yaw.append(self.yaw)
        tr.v.append(v)
        tr.w.append(w)
        tr.loc.append(loc)
        tr.phase.append(phase)
        # exact arc integration
        th = self.yaw
        if abs(w) < 1e-9:
            self.x += v * self.dt * np.cos(th)
            self.y += v * self.dt * np.sin(th)
        else:
            self.x += v / w * (np.sin(th + w * self.dt) - np.sin(th))
            self.y += -v / w * (np.cos(th + w * self.dt) - np.cos(th))
        self.yaw = float(wrap_angle(th + w * self.dt))
        self.t += self.dt

    def pause(self, seconds: float, loc: str, phase: str = "pause") -> None:
        for _ in range(int(round(seconds / self.dt))):
            self.step(0.0, 0.0, loc, phase)

    def turn_to(self, yaw: float, omega: float, loc: str, phase: str) -> None:
        while True:
            err = float(wrap_angle(yaw - self.yaw))
            if abs(err) < 1e-3:
                break
            w = np.sign(err) * min(omega, abs(err) / self.dt)
            self.step(0.0, float(w), loc, phase)

    def drive(self, distance: float, speed: float, loc: str, phase: str) -> None:
        """Straight line along the current heading (negative = reverse)."""
        n = int(np.ceil(abs(distance) / (speed * self.dt)))
        v = distance / (n * self.dt) if n else 0.0
        for _ in range(n):
            self.step(v, 0.0, loc, phase)

    def go_to(self, xy, speed: float, omega: float, loc: str) -> None:
        dx, dy = xy[0] - self.x, xy[1] - self.y
        d = float(np.hypot(dx, dy))
        if d < 1e-3:
            return
        self.turn_to(float(np.arctan2(dy, dx)), omega, loc, "transit")
        self.drive(d, speed, loc, "transit")


def plan_trajectory(
    world: IndoorWorld, cfg: IndoorSimConfig, renderer: RGBDRenderer, rng: np.random.Generator
) -> _Trace:
    """The protocol above as a true trajectory sampled every ``cfg.sim_dt_s``."""
    route = [loc for loc in world.route if loc in cfg.locations]
    unknown = [loc for loc in cfg.locations if loc not in world.locations]
    if unknown:
        raise ConfigError(
            f"--locations: {unknown} not in scenario {world.name!r} (has {sorted(world.locations)})"
        )
    start = world.locations[route[0]]
    drv = _Driver((start[0], start[1], rng.uniform(-np.pi, np.pi)), cfg.sim_dt_s)
    rb = cfg.robot
    check_every = max(1, int(round(0.1 / cfg.sim_dt_s)))
    for i, loc in enumerate(route):
        if i > 0:
            for wp in world.waypoints.get(loc, ()):
                drv.go_to(wp, rb.speed_m_s, TRANSIT_OMEGA_RAD_S, "transit")
            drv.go_to(world.locations[loc], rb.speed_m_s, TRANSIT_OMEGA_RAD_S, "transit")
        qr_id = world.location_qr[loc]
        q = world.landmarks.qr_by_id[qr_id]
        omega = float(rng.uniform(cfg.omega_min, cfg.omega_max))
        # 1. rotate until the code is found (at most two turns)
        n_max = int(np.ceil(4 * np.pi / (omega * cfg.sim_dt_s)))
        for k in range(n_max):
            if k % check_every == 0 and renderer.landmark_in_view((drv.x, drv.y, drv.yaw), qr_id):
                break
            drv.step(0.0, omega, loc, "rotate")
        else:
            raise ConfigError(f"scenario {world.name!r}: code {qr_id} is never in view from location {loc}")
        # align with ±Y (the one facing the code)
        facing = float(wrap_angle(q.normal + np.pi))
        target = np.pi / 2 if np.sin(facing) >= 0 else -np.pi / 2
        drv.turn_to(target, omega, loc, "align")
        drv.pause(1.0, loc, "pause")
        sign = 1.0 if target > 0 else -1.0  # forward = +Y when facing +Y
        for _ in range(cfg.repeats):
            drv.drive(sign * cfg.trip_plus_m, rb.speed_m_s, loc, "plus_out")
            drv.pause(0.5, loc, "pause")
            drv.drive(-sign * cfg.trip_plus_m, rb.speed_m_s, loc, "plus_back")
            drv.pause(0.5, loc, "pause")
            drv.drive(-sign * cfg.trip_minus_m, rb.speed_m_s, loc, "minus_out")
            drv.pause(0.5, loc, "pause")
            drv.drive(sign * cfg.trip_minus_m, rb.speed_m_s, loc, "minus_back")
            drv.pause(1.0, loc, "at_mark")
    return drv.trace


# ------------------------------------------------------------------------------------------------------
# proprioceptive sensors
# ------------------------------------------------------------------------------------------------------
def simulate_encoders(
    v: np.ndarray, w: np.ndarray, dt: float, rb: RobotParams, rng: np.random.Generator
) -> np.ndarray:
    """(T, 2) cumulative (left, right) encoder ticks at each step start, from commanded (v, ω) (T,)."""
    phi_l = (v - w * rb.wheel_base_m / 2) * dt / rb.wheel_radius_m
    phi_r = (v + w * rb.wheel_base_m / 2) * dt / rb.wheel_radius_m
    meas_l = phi_l * (1 + rb.scale_error_left) * (1 + rng.normal(0, rb.slip_sigma, len(v)))
    meas_r = phi_r * (1 + rb.scale_error_right) * (1 + rng.normal(0, rb.slip_sigma, len(v)))
    cum = np.stack(
        [np.concatenate([[0.0], np.cumsum(meas_l)[:-1]]), np.concatenate([[0.0], np.cumsum(meas_r)[:-1]])], 1
    )
    return np.floor(cum * rb.ticks_per_rev / (2 * np.pi)).astype(np.int64)


def simulate_imu(w: np.ndarray, dt: float, imu: ImuParams, rng: np.random.Generator) -> np.ndarray:
    """(T,) measured yaw rate (rad/s): truth + random-walk bias + white noise."""
    bias = imu.bias_rad_s + np.cumsum(rng.normal(0, imu.bias_walk_rad_s_sqrt_s * np.sqrt(dt), len(w)))
    return w + bias + rng.normal(0, imu.noise_rad_s, len(w))


def odometry_bounds(cfg: IndoorSimConfig, duration_s: float) -> dict:
    """The bounds of the loader's encoder + IMU odometry (``datasets/indoor.py``) per frame interval that this
    error model keeps, in the form of the ``odometry`` config section (DESIGN §2), and the terms they come
    from (``basis``). With n = sim steps per frame, Δt = n·dt, v, ω the largest speed and turn rate,
    K = :data:`ODOMETRY_BOUND_SIGMAS` and every sum × :data:`ODOMETRY_BOUND_MARGIN`:

    * ``trans_bound_frac``: the larger wheel calibration error + K·σ_slip/√(2n) (the distance of a straight
      step is the mean of 2n slipped wheel increments) + half the heading bound (the chord's direction);
    * ``trans_bound_m``: the chord model ``(Δs cos(Δθ/2), Δs sin(Δθ/2))`` when a frame holds a turn and a drive,
      at most v·Δt·sin(ω·Δt/2); one encoder pulse per wheel, r·2π/pulses; slip and calibration of the wheels'
      opposite travel in an in-place turn, (K·√(2n)·σ_slip/2 + calibration)·ω·(b/2)·dt·(n or 1);
    * ``yaw_bound_deg``: the IMU bias over the run, (|b₀| + K·σ_walk·√T)·Δt (T = ``duration_s``), and its white
      noise integrated over n samples, K·σ_noise·dt·√n.

    Slip, the IMU noise and the bias walk are Gaussian (unbounded): K = 5 standard deviations, a bias walk's
    largest excursion over the run included (P ≈ 10⁻⁶ per run)."""
    rb, imu, dt = cfg.robot, cfg.imu, cfg.sim_dt_s
    n = max(1, int(round(1.0 / (cfg.rate_hz * dt))))
    frame_dt = n * dt
    k, m = ODOMETRY_BOUND_SIGMAS, ODOMETRY_BOUND_MARGIN
    v = rb.speed_m_s
    w = max(cfg.omega_max, TRANSIT_OMEGA_RAD_S)
    calib = max(abs(rb.scale_error_left), abs(rb.scale_error_right))
    wheel_turn = w * rb.wheel_base_m / 2 * dt  # each wheel's travel per sim step of an in-place turn (m)
    imu_bias = (abs(imu.bias_rad_s) + k * imu.bias_walk_rad_s_sqrt_s * np.sqrt(duration_s)) * frame_dt
    imu_noise = k * imu.noise_rad_s * dt * np.sqrt(n)
    terms = {
        # (+ half the heading error: the chord's direction is off by that much)
        "scale_frac": calib + k * rb.slip_sigma / np.sqrt(2 * n) + (imu_bias + imu_noise) / 2,
        "chord_m": v * frame_dt * np.sin(w * frame_dt / 2),
        "ticks_m": rb.wheel_radius_m * 2 * np.pi / rb.ticks_per_rev,
        "turn_slip_m": k * np.sqrt(2 * n) * rb.slip_sigma / 2 * wheel_turn + calib * wheel_turn * n,
        "imu_bias_rad": imu_bias,
        "imu_noise_rad": imu_noise,
    }
    trans_m = terms["chord_m"] + terms["ticks_m"] + terms["turn_slip_m"]
    yaw = terms["imu_bias_rad"] + terms["imu_noise_rad"]
    def up6(x: float) -> float:  # rounded up to 6 decimals
        return float(np.ceil(x * 1e6) / 1e6)

    return {
        "trans_bound_frac": up6(m * terms["scale_frac"]),
        "trans_bound_m": up6(m * trans_m),
        "yaw_bound_deg": up6(np.rad2deg(m * yaw)),
        "yaw_bound_frac": 0.0,
        "yaw_bound_deg_per_m": 0.0,
        "basis": {**{key: float(val) for key, val in terms.items()}, "frame_dt_s": frame_dt, "sigmas": k,
                  "margin": m, "duration_s": float(duration_s)},
    }


# ------------------------------------------------------------------------------------------------------
# LiDAR
# ------------------------------------------------------------------------------------------------------
def spurious_box(
    world: IndoorWorld, location: str, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Segments (4, 2) × 2 of the location's fault box (``world.fault_boxes``), each side jittered by ≤ 2 cm:
    clutter against the wall next to the code whose corners lie closer to the code than its true corner, so
    Eq. 9 picks a wrong corner (the fusion paper's location C, Fig. 11)."""
    x0, y0, x1, y1 = np.asarray(world.fault_boxes[location], dtype=float) + rng.uniform(-0.02, 0.02, 4)
    pts = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    return pts, np.roll(pts, -1, axis=0)


def simulate_scan(
    pose,
    world: IndoorWorld,
    angles: np.ndarray,
    profile,
    cfg: IndoorSimConfig,
    rng: np.random.Generator,
    extra_segments: tuple[np.ndarray, np.ndarray] | None = None,
    beam_poses: np.ndarray | None = None,
) -> np.ndarray:
    """(M,) ranges (m, ``inf`` = no return) of one sweep from the true LiDAR pose, or — ``beam_poses``
    (M, 3) — from the pose the rotating LiDAR had when it fired each beam (motion skew)."""
    if beam_poses is not None:
        x, y, yaw = beam_poses[:, 0], beam_poses[:, 1], beam_poses[:, 2]
        origin = beam_poses[:, :2]
    else:
        x, y, yaw = pose
        origin = (x, y)
    jitter = rng.uniform(-1, 1, len(angles)) * profile.azimuth_bound_rad * 0.5
    a = yaw + angles + jitter
    dirs = np.stack([np.cos(a), np.sin(a)], axis=1)
    a1, a2 = world.a1, world.a2
    if extra_segments is not None:
        a1 = np.concatenate([a1, extra_segments[0]])
        a2 = np.concatenate([a2, extra_segments[1]])
    r, _ = cast_rays(origin, dirs, a1, a2, max_range=profile.max_range_m)
    if world.glass and cfg.glass_return_deg < 90.0:
        r = _through_glass(world, np.broadcast_to(np.asarray(origin, dtype=float), dirs.shape), dirs, r, a1, a2,
                           profile.max_range_m, np.deg2rad(cfg.glass_return_deg))
    noise = np.clip(
        rng.normal(0, cfg.lidar_range_sigma_m, len(r)),
        -profile.range_bound_m * 0.99,
        profile.range_bound_m * 0.99,
    )
    r = r + noise
    out = rng.uniform(size=len(r)) < cfg.lidar_outlier_prob
    r = np.where(
        out & np.isfinite(r),
        rng.uniform(profile.min_range_m, np.maximum(np.where(np.isfinite(r), r, 1.0), profile.min_range_m)),
        r,
    )
    drop = rng.uniform(size=len(r)) < cfg.lidar_dropout_prob
    r = np.where(drop | (r < profile.min_range_m), np.inf, r)
    return r


def _through_glass(world: IndoorWorld, origin: np.ndarray, dirs: np.ndarray, r: np.ndarray, a1, a2,
                   max_range: float, return_rad: float) -> np.ndarray:
    """Ranges ``r`` (R,) with the beams that hit a glass pane of ``world`` farther than ``return_rad`` from its
    normal passed through it: cast on from just behind the pane (what lies beyond, or no return)."""
    hit = np.isfinite(r)
    if not hit.any():
        return r
    idx = np.flatnonzero(hit)
    p = origin[idx] + r[idx, None] * dirs[idx]
    pane = on_glass(world, p)
    if not np.any(pane >= 0):
        return r
    g = np.asarray(world.glass, dtype=float)[np.maximum(pane, 0)]
    e = g[:, 2:] - g[:, :2]
    normal = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]
    incidence = np.arccos(np.clip(np.abs(np.sum(normal * dirs[idx], axis=1)), 0.0, 1.0))
    through = (pane >= 0) & (incidence > return_rad)
    if not through.any():
        return r
    k = idx[through]
    start = p[through] + 1e-6 * dirs[k]
    more, _ = cast_rays(start, dirs[k], a1, a2, max_range=max_range - float(np.min(r[k])))
    out = r.copy()
    out[k] = np.where(np.isfinite(more) & (r[k] + more <= max_range), r[k] + more, np.inf)
    return out


def walking_people(world: IndoorWorld, cfg: IndoorSimConfig, duration_s: float,
                   rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per person, (waypoint times (W,), waypoints (W, 2)): walks at ``people_speed_m_s`` (±20 % per leg)
    between points drawn in the free space (at least 0.4 m from walls), pausing 0–3 s at each."""
    from shapely import contains_xy

    inner = world.free.buffer(-0.4)
    b = inner.bounds
    out = []
    for _ in range(cfg.people):  # a few people
        pts = []
        while len(pts) < 2 + int(duration_s * cfg.people_speed_m_s / 2.0):
            c = rng.uniform(b[:2], b[2:], size=(64, 2))
            pts.extend(c[contains_xy(inner, c[:, 0], c[:, 1])].tolist())
        pts = np.asarray(pts)
        times, way, t = [0.0], [pts[0]], 0.0
        for q in pts[1:]:  # straight legs (the free space is nearly convex), a pause at each point
            if t > duration_s:
                break
            t += float(np.linalg.norm(q - way[-1])) / (cfg.people_speed_m_s * rng.uniform(0.8, 1.2))
            times.append(t)
            way.append(q)
            t += rng.uniform(0.0, 3.0)
            times.append(t)
            way.append(q)
        out.append((np.asarray(times), np.asarray(way)))
    return out


def people_segments(paths, t: float, robot_xy, cfg: IndoorSimConfig, sides: int = 8):
    """Wall-like segments (a1, a2) of the people's legs at time ``t`` (two ``sides``-gons each, side by side
    across the walking direction); a person never comes closer than 0.6 m to the robot (steps aside)."""
    if not paths:
        return None
    a1s, a2s = [], []
    ang = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    ring = cfg.people_leg_radius_m * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    for times, way in paths:  # a few people
        c = np.array([np.interp(t, times, way[:, 0]), np.interp(t, times, way[:, 1])])
        j = min(int(np.searchsorted(times, t)), len(times) - 1)
        heading = way[j] - way[max(j - 1, 0)]
        if np.linalg.norm(heading) < 1e-9:
            heading = np.array([1.0, 0.0])
        side = np.array([-heading[1], heading[0]]) / np.linalg.norm(heading)
        away = c - np.asarray(robot_xy, dtype=float)
        dist = float(np.linalg.norm(away))
        if dist < 0.6:
            c = np.asarray(robot_xy) + (away / dist if dist > 1e-9 else side) * 0.6
        for leg in (c + 0.5 * cfg.people_leg_spacing_m * side, c - 0.5 * cfg.people_leg_spacing_m * side):
            v = leg + ring
            a1s.append(v)
            a2s.append(np.roll(v, -1, axis=0))
    return np.concatenate(a1s), np.concatenate(a2s)


def mounted(poses: np.ndarray, mount: tuple[float, float, float]) -> np.ndarray:
    """(N, 3) LiDAR poses of base poses ``poses`` (N, 3) with the laser at ``mount`` = (dx m, dy m, dyaw deg)
    in the base frame."""
    dx, dy, dyaw = mount
    return compose(poses, np.array([dx, dy, np.deg2rad(dyaw)]))


def slam_map(world: IndoorWorld, cfg: IndoorSimConfig, profile, rng: np.random.Generator, source: str = ""):
    """The published occupancy grid as the fusion paper made its own (§5): by SLAM from a mapping run.

    The robot scans (the RPLIDAR model) from poses ``mapping_spacing_m`` apart over the free space (at least
    0.3 m from walls, random headings) while ``world.mapping_clutter`` (chairs, boxes) stands in the room;
    the scans are fused into a log-odds grid (:func:`~hybridloc_cli.maps.occupancy.build_from_scans`) at the
    poses the SLAM estimated — the true poses with a bounded error (uniform within ``± slam_pos_error_m`` and
    ``± slam_yaw_error_deg``). The test runs happen later, with the clutter gone: the map has the blur of SLAM
    and objects that are no longer there. The landmark file, in contrast, holds surveyed coordinates (the
    paper
    measured distances by hand to refine the landmarks).
    """
    from shapely import contains_xy

    from ..maps.occupancy import build_from_scans

    b = world.bounds
    h = cfg.mapping_spacing_m
    gx, gy = np.meshgrid(np.arange(b[0] + 0.3, b[2], h), np.arange(b[1] + 0.3, b[3], h))
    inner = world.free.buffer(-0.3)
    keep = contains_xy(inner, gx.ravel(), gy.ravel())
    xy = np.column_stack([gx.ravel()[keep], gy.ravel()[keep]])
    n = len(xy)
    yaw = rng.uniform(-np.pi, np.pi, n)
    truth = np.column_stack([xy, yaw])
    angles = profile.azimuths_rad
    clutter = None
    if world.mapping_clutter:
        pts = [np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) for x0, y0, x1, y1 in world.mapping_clutter]
        clutter = (np.concatenate(pts), np.concatenate([np.roll(p, -1, axis=0) for p in pts]))
    scan_cfg = IndoorSimConfig(
        lidar_outlier_prob=cfg.lidar_outlier_prob, lidar_dropout_prob=cfg.lidar_dropout_prob
    )
    ranges = np.array([simulate_scan(p, world, angles, profile, scan_cfg, rng, clutter) for p in truth])
    est = truth.copy()
    est[:, :2] += rng.uniform(-cfg.slam_pos_error_m, cfg.slam_pos_error_m, (n, 2))
    est[:, 2] += np.deg2rad(rng.uniform(-cfg.slam_yaw_error_deg, cfg.slam_yaw_error_deg, n))
    return build_from_scans(
        est, ranges, angles, resolution_m=cfg.map_resolution_m, max_range_m=profile.max_range_m, source=source
    )


# ------------------------------------------------------------------------------------------------------
# the whole scenario
# ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class IndoorSimResult:
    out: Path
    frames: int
    duration_s: float
    scenario_path: Path


def simulate_indoor(
    out: str | Path, cfg: IndoorSimConfig | None = None, progress: bool = False
) -> IndoorSimResult:
    """Simulate ``cfg.scenario`` and write the scenario directory ``out`` (see the module docstring)."""
    import cv2

    cfg = cfg or IndoorSimConfig()
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise ConfigError(f"--out {out}: directory exists and is not empty")
    world = get_world(cfg.scenario)
    if cfg.malfunction_location is not None and cfg.malfunction_location not in world.locations:
        raise ConfigError(f"malfunction location {cfg.malfunction_location!r} not in scenario {world.name!r}")
    rng_traj, rng_enc, rng_imu, rng_lidar, rng_cam, rng_prior, rng_fault = (
        np.random.default_rng([cfg.seed, k]) for k in range(7)
    )
    rng_people = np.random.default_rng([cfg.seed, 8])
    K = CameraIntrinsics()
    ext = CameraExtrinsics()
    profile = get_profile("rplidar")
    renderer = RGBDRenderer(world, K, ext, lidar_height_m=profile.mount_height_m)
    trace = plan_trajectory(world, cfg, renderer, rng_traj)
    t = np.asarray(trace.t)
    v = np.asarray(trace.v)
    w = np.asarray(trace.w)
    ticks = simulate_encoders(v, w, cfg.sim_dt_s, cfg.robot, rng_enc)
    gyro = simulate_imu(w, cfg.sim_dt_s, cfg.imu, rng_imu)
    gyro_int = np.concatenate([[0.0], np.cumsum(gyro * cfg.sim_dt_s)[:-1]])  # integral up to each step start

    step = int(round(1.0 / (cfg.rate_hz * cfg.sim_dt_s)))
    sweep_steps = 0 if cfg.lidar_rate_hz <= 0 else int(round(1.0 / (cfg.lidar_rate_hz * cfg.sim_dt_s)))
    idx = np.arange(0, len(t), step)
    n = len(idx)
    angles = profile.azimuths_rad
    (out / "lidar").mkdir(parents=True)
    (out / "camera" / "rgb").mkdir(parents=True)
    (out / "camera" / "depth").mkdir(parents=True)
    ranges = np.empty((n, len(angles)), dtype=np.float32)
    lidar_lag = int(round(cfg.lidar_time_offset_s / cfg.sim_dt_s))
    camera_lag = int(round(cfg.camera_time_offset_s / cfg.sim_dt_s))
    paths = walking_people(world, cfg, float(t[-1]), rng_people)
    tx, ty, tyaw = np.asarray(trace.x), np.asarray(trace.y), np.asarray(trace.yaw)

    # malfunction bursts at the chosen location: the box appears / disappears every ~2 s
    box_segments = None
    box_on = False
    rows = []
    it = range(n)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="simulate-indoor", unit="frame")
    for f in it:
        k = int(idx[f])
        pose = (trace.x[k], trace.y[k], trace.yaw[k])
        loc, phase = trace.loc[k], trace.phase[k]
        faulty = (
            cfg.malfunction_location is not None and loc == cfg.malfunction_location and phase != "transit"
        )
        extra = None
        if faulty:
            if rng_fault.uniform() < 1.0 / (2.0 * cfg.rate_hz):  # toggle on average every 2 s
                box_on = not box_on and rng_fault.uniform() < cfg.spurious_burst_prob * 2
                has_box = box_on and loc in world.fault_boxes
                box_segments = spurious_box(world, loc, rng_fault) if has_box else None
            extra = box_segments
        else:
            box_on, box_segments = False, None
        # the sweep starts lidar_time_offset_s after the frame's time and takes 1 / lidar_rate_hz: beam i is fired
        # i/M of the way through it (motion skew), from the laser's true mount on the base
        k_l = min(max(k + lidar_lag, 0), len(t) - 1)
        ks = np.minimum(
            k_l + np.round(np.arange(len(angles)) / len(angles) * sweep_steps).astype(int), len(t) - 1
        )
        beam_poses = mounted(np.column_stack([tx[ks], ty[ks], tyaw[ks]]), cfg.lidar_mount_error)
        seen = extra
        legs = people_segments(paths, float(t[k_l]), (tx[k_l], ty[k_l]), cfg)
        if legs is not None:
            seen = legs if extra is None else (np.concatenate([extra[0], legs[0]]), np.concatenate([extra[1], legs[1]]))
        ranges[f] = simulate_scan(pose, world, angles, profile, cfg, rng_lidar, seen, beam_poses)
        rgb_name = depth_name = ""
        if f % cfg.camera_every == 0:
            bias = 0.0
            if faulty:
                q = world.landmarks.qr_by_id[world.location_qr[loc]]
                view = abs(float(wrap_angle(pose[2] - (q.normal + np.pi))))
                bias = cfg.depth_error_max_m * min(1.0, view / np.deg2rad(30.0)) * rng_fault.uniform(0.5, 1.0)
            k_c = min(max(k + camera_lag, 0), len(t) - 1)
            view = renderer.render((tx[k_c], ty[k_c], tyaw[k_c]), rng_cam, qr_depth_bias_m=bias)
            rgb_name = f"camera/rgb/{f:06d}.png"
            depth_name = f"camera/depth/{f:06d}.png"
            # zlib level 1: lossless like any level (the same pixels), 2.7× faster to write than level 6 (26 vs 70
            # ms per RGB + depth pair, measured) for ~30 % larger files; at level 6 writing was 163 of the 265 s
            # a seed of ubot-lab took (cProfile)
            png = [cv2.IMWRITE_PNG_COMPRESSION, 1]
            cv2.imwrite(str(out / rgb_name), view.rgb, png)
            cv2.imwrite(str(out / depth_name), np.round(view.depth_m * 1000.0).astype(np.uint16), png)
        # prior: truth displaced uniformly in the disc / yaw interval (bounds hold by construction)
        rho = cfg.prior_pos_radius_m * np.sqrt(rng_prior.uniform())
        phi = rng_prior.uniform(-np.pi, np.pi)
        yr = float(np.deg2rad(cfg.prior_yaw_radius_deg))
        k_prev = int(idx[f - 1]) if f > 0 else k
        dt = t[k] - t[k_prev]
        rows.append(
            {
                "frame": f,
                "timestamp_s": round(float(t[k]), 6),
                "gt_x_m": pose[0],
                "gt_y_m": pose[1],
                "gt_yaw_rad": pose[2],
                "location": loc,
                "phase": phase,
                "enc_left_ticks": int(ticks[k, 0]),
                "enc_right_ticks": int(ticks[k, 1]),
                "imu_yaw_rate_rad_s": float((gyro_int[k] - gyro_int[k_prev]) / dt)
                if dt > 0
                else float(gyro[k]),
                "imu_dyaw_rad": float(gyro_int[k] - gyro_int[k_prev]),
                "prior_x_m": pose[0] + rho * np.cos(phi),
                "prior_y_m": pose[1] + rho * np.sin(phi),
                "prior_yaw_rad": float(wrap_angle(pose[2] + rng_prior.uniform(-yr, yr))),
                "prior_pos_radius_m": cfg.prior_pos_radius_m,
                "prior_yaw_radius_rad": yr,
                "spurious_corner": int(extra is not None),
                "qr_depth_fault": int(faulty),
                "rgb": rgb_name,
                "depth": depth_name,
            }
        )
    np.save(out / "lidar" / "ranges.npy", ranges)
    np.save(out / "lidar" / "angles.npy", angles.astype(np.float64))
    with open(out / "frames.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)
    with open(out / "truth.csv", "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["frame", "timestamp_s", "x_m", "y_m", "yaw_rad", "location"])
        for r in rows:
            wr.writerow(
                [r["frame"], r["timestamp_s"], r["gt_x_m"], r["gt_y_m"], r["gt_yaw_rad"], r["location"]]
            )

    # published map: built by SLAM from a mapping run (default) or the floor plan rasterised exactly
    if cfg.map_source == "slam":
        grid = slam_map(
            world, cfg, profile, np.random.default_rng([cfg.seed, 7]), source=str(out / "map.yaml")
        )
    else:
        b = world.bounds
        pad = 0.5
        grid = rasterize_segments(
            world.a1,
            world.a2,
            (b[0] - pad, b[1] - pad, b[2] + pad, b[3] + pad),
            cfg.map_resolution_m,
            thickness_m=0.1,
            free_polygons=world.free,
            source=str(out / "map.yaml"),
        )
    write_ros_map(grid, out / "map.yaml")
    write_landmarks(world.landmarks, out / "landmarks.yaml")

    meta = {
        "format": SCENARIO_FORMAT,
        "version": 1,
        "scenario": cfg.scenario,
        "seed": cfg.seed,
        "crs": "local",
        "map": "map.yaml",
        "landmarks": "landmarks.yaml",
        "frames": "frames.csv",
        "truth": "truth.csv",
        "sensor": "rplidar",
        "lidar": {
            "ranges": "lidar/ranges.npy",
            "angles": "lidar/angles.npy",
            "frame": "robot base (x fwd, y left)",
        },
        "camera": {
            "intrinsics": asdict(K),
            "extrinsics": {"psi": ext.psi.tolist(), "delta": ext.delta.tolist()},
            "depth_scale_m": 0.001,
            "every": cfg.camera_every,
        },
        "map_bounds": {"pos_bound_m": cfg.map_pos_bound_m, "angle_bound_deg": cfg.map_angle_bound_deg},
        "prior": {"pos_radius_m": cfg.prior_pos_radius_m, "yaw_radius_deg": cfg.prior_yaw_radius_deg},
        # what the encoder + IMU odometry's increment errors keep per frame (the loader declares them as the
        # run's odometry.* bounds, for hybrid-track)
        "odometry_bounds": odometry_bounds(cfg, float(t[-1])),
        "locations": {k: list(v) for k, v in world.locations.items() if k in cfg.locations},
        "location_qr": {k: v for k, v in world.location_qr.items() if k in cfg.locations},
        "parameters": _plain(asdict(cfg)),
        "frames_count": n,
        "duration_s": float(t[idx[-1]]),
    }
    (out / "scenario.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return IndoorSimResult(out, n, float(t[idx[-1]]), out / "scenario.yaml")


def _plain(obj):
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


__all__ = [
    "IndoorSimConfig",
    "RobotParams",
    "ImuParams",
    "IndoorSimResult",
    "simulate_indoor",
    "plan_trajectory",
    "simulate_encoders",
    "simulate_imu",
    "odometry_bounds",
    "simulate_scan",
    "spurious_box",
    "SCENARIO_FORMAT",
]
