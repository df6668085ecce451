"""The simulated world: a walled field, one yellow goal, an orange ball and a
two-wheeled robot with a wide-angle and an omnidirectional camera, on PyBullet in
DIRECT mode, rendered headless by TinyRenderer.

Frames: world x along the field towards the goal, y to the left, z up, origin at the
field's centre on the floor. Robot frame: x forward, y left, z up, origin on the axle's
midpoint; yaw is counter-clockwise from world x, radians. Lockstep: time moves only by
:meth:`SimWorld.step`; the same seed and the same calls give the same numbers.

Over 400 lines: one PyBullet world (bodies, physics, both cameras' renders) whose
methods share the client id and body handles; the camera models are already apart.
"""

from __future__ import annotations

import functools
import logging
import math
import operator
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar, cast

import cv2
import numpy as np
import pybullet as p

from hal.camera import CameraModel, OmniMirrorModel, PinholeModel
from hal.drive import WheelSample
from hal.errors import ConfigError, InvalidCommandError, NotConnectedError, StrataError
from sim_backend.config import DEFAULT_WORLD_PATH, OmniCameraConfig, WorldConfig, load_world

__all__ = ["CAMERAS", "DEFAULT_WORLD_PATH", "SimWorld", "load_world"]

log = logging.getLogger(__name__)

#: The cameras every sim world has.
CAMERAS = ("wide", "omni")


class _Bullet:
    """One PyBullet physics client: every ``pybullet`` function, bound to it.

    Like ``pybullet_utils.bullet_client.BulletClient``, but that one connects with
    ``options=""``, which makes PyBullet print "argv[0]=" on stdout.
    """

    def __init__(self) -> None:
        self.client_id = p.connect(p.DIRECT)
        if self.client_id < 0:
            raise StrataError("could not start a PyBullet DIRECT client")

    def __getattr__(self, name: str) -> Any:
        attr = getattr(p, name)
        if callable(attr):
            return functools.partial(attr, physicsClientId=self.client_id)
        return attr


_F = TypeVar("_F", bound=Callable[..., Any])


def _locked(method: _F) -> _F:
    """Serialise a SimWorld method: PyBullet clients are not thread-safe, and a hal
    peer reads the wheels from one thread while another steps the world."""

    @functools.wraps(method)
    def wrapper(self: SimWorld, *args: Any, **kwargs: Any) -> Any:
        with self._lock:
            return method(self, *args, **kwargs)

    return cast(_F, wrapper)


def _rgba(rgb: Sequence[float]) -> list[float]:
    return [*rgb, 1.0]


def _projection_matrix(
    w: int, h: int, fx: float, fy: float, near: float, far: float
) -> list[float]:
    """OpenGL projection (column-major, as PyBullet wants) of a pinhole camera with
    focal lengths fx, fy in pixels and the principal point at the image centre."""
    m = [0.0] * 16
    m[0] = 2.0 * fx / w
    m[5] = 2.0 * fy / h
    # TinyRenderer samples each pixel at its corner, not its centre: shift the image
    # half a pixel so pixel (j, i) shows the ray through (j + 0.5, i + 0.5).
    m[8] = 1.0 / w
    m[9] = 1.0 / h
    m[10] = -(far + near) / (far - near)
    m[11] = -1.0
    m[14] = -2.0 * far * near / (far - near)
    return m


def _view_matrix(eye: np.ndarray, axes: np.ndarray) -> list[float]:
    """OpenGL view matrix (column-major) for a camera at ``eye`` whose rows of ``axes``
    are its x right, y down, z forward directions in the world."""
    # OpenGL's camera looks down -z with y up: flip our y and z.
    r = np.stack([axes[0], -axes[1], -axes[2]])
    t = -r @ eye
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m.T.reshape(-1).tolist()


def _camera_axes(yaw: float, pitch_down: float) -> np.ndarray:
    """Rows x right, y down, z forward (robot frame) of a camera facing bearing ``yaw``
    (rad, positive left) tilted down by ``pitch_down`` rad."""
    z = np.array(
        [
            math.cos(pitch_down) * math.cos(yaw),
            math.cos(pitch_down) * math.sin(yaw),
            -math.sin(pitch_down),
        ]
    )
    x = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    y = np.cross(z, x)
    return np.stack([x, y, z])


class _OmniRig:
    """Several pinhole views around the mirror's viewpoint and the lookup table that
    turns them into the hyperbolic-mirror image, computed once."""

    def __init__(self, c: OmniCameraConfig) -> None:
        size, n = c.size, c.views
        self.view_w, self.view_h, self.n = c.view_width, c.view_height, n
        r_max = c.radius_px
        self.model = OmniMirrorModel(
            size, size, size / 2, size / 2, r_max, r_max * c.xi, c.mirror_height_m, c.xi
        )
        m = self.model
        jj, ii = np.meshgrid(np.arange(size), np.arange(size))
        u, v = jj + 0.5, ii + 0.5  # pixel centres (hal.camera: (0, 0) is a corner)
        r = np.hypot(u - m.cx, v - m.cy)
        r_min = float(m.radius_of_distance(c.min_distance_m))
        inside = (r <= r_max) & (r >= r_min)
        bearing = m.bearing_of_pixel(u, v)
        rho = m.distance_of_radius(r)
        # On the horizon circle rho is infinite: the ray is horizontal.
        depression = np.where(np.isfinite(rho), np.arctan2(m.mirror_height_m, rho), 0.0)
        d = np.stack(
            [
                np.cos(depression) * np.cos(bearing),
                np.cos(depression) * np.sin(bearing),
                -np.sin(depression),
            ],
            axis=-1,
        )
        sector = np.round(bearing / (2 * math.pi / n)).astype(int) % n
        # Each view is pitched to the middle of the band it must cover.
        self.pitch = 0.5 * math.atan2(m.mirror_height_m, c.min_distance_m)
        self.axes = [_camera_axes(2 * math.pi * k / n, self.pitch) for k in range(n)]
        xc = np.zeros(r.shape)
        yc = np.zeros(r.shape)
        for k in range(n):
            sel = inside & (sector == k)
            cam = d[sel] @ self.axes[k].T
            xc[sel] = cam[:, 0] / cam[:, 2]
            yc[sel] = cam[:, 1] / cam[:, 2]
        tx = float(np.max(np.abs(xc[inside])))
        ty = float(np.max(np.abs(yc[inside])))
        # One pixel of margin keeps every sample inside its own view of the atlas.
        self.fx = (self.view_w / 2 - 1.0) / tx
        self.fy = (self.view_h / 2 - 1.0) / ty
        map_x = self.fx * xc + self.view_w / 2 - 0.5 + sector * self.view_w
        map_y = self.fy * yc + self.view_h / 2 - 0.5
        # Outside the mirror circle: far off the atlas, so the constant border (black) fills it.
        map_x = np.where(inside, map_x, -100.0).astype(np.float32)
        map_y = np.where(inside, map_y, -100.0).astype(np.float32)
        self.map_x, self.map_y = map_x, map_y
        self.map1, self.map2 = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
        self.hfov_deg = math.degrees(2 * math.atan(tx))
        self.vfov_deg = math.degrees(2 * math.atan(ty))

    def remap(self, atlas: np.ndarray) -> np.ndarray:
        # Nearest, not bilinear: blending an orange ball's edge with the green floor
        # gives yellow, the goal's colour. Nearest keeps every pixel a scene colour and
        # makes the remapped segmentation mask match the image pixel for pixel.
        return cv2.remap(
            atlas,
            self.map1,
            self.map2,
            cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )

    def remap_ids(self, atlas_seg: np.ndarray) -> np.ndarray:
        """Body ids of the views remapped like the image; -1 outside the mirror."""
        ids = cv2.remap(
            atlas_seg.astype(np.int16),
            self.map1,
            self.map2,
            cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=-1,
        )
        return ids.astype(np.int32)


class SimWorld:
    """The PyBullet world behind the simulated hardware.

    ``world_cfg`` is the world's typed config (:func:`load_world`); ``seed`` draws the random
    start poses (``[start] mode = "random"``). Nothing touches PyBullet before
    :meth:`connect`.
    """

    def __init__(self, world_cfg: WorldConfig, seed: int) -> None:
        try:  # ints and numpy integers, not floats, strings or bools
            index = -1 if isinstance(seed, bool) else operator.index(seed)
        except TypeError:
            index = -1
        if index < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
        seed = index
        self.cfg = world_cfg
        self.seed = seed
        self._lock = threading.RLock()
        self._rng = np.random.default_rng(seed)
        self._bc: _Bullet | None = None
        self._cmd = (0.0, 0.0)  # commanded wheel torques, N m
        self._engaged = False  # an idle motor makes no torque
        self._time_ns = 0
        self._substep_s: float | None = None
        wc = world_cfg.cameras.wide
        self._wide = PinholeModel.from_fov(
            wc.width, wc.height, wc.hfov_deg, wc.vfov_deg, wc.tilt_deg
        )
        self._omni = _OmniRig(world_cfg.cameras.omni)
        r = world_cfg.robot
        self._base_z = r.ground_clearance_m + r.body_height_m / 2  # base origin above floor

    # -- life cycle -----------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._bc is not None

    @property
    def sim_time_s(self) -> float:
        """Simulated time since connect(), seconds."""
        return self._time_ns * 1e-9

    @property
    def sim_time_ns(self) -> int:
        return self._time_ns

    @_locked
    def connect(self) -> None:
        """Start PyBullet (DIRECT), build the world, place robot and ball."""
        if self._bc is not None:
            return
        bc = _Bullet()
        self._bc = bc
        # A reconnect starts over: same seed, same start, time zero.
        self._rng = np.random.default_rng(self.seed)
        self._time_ns, self._substep_s = 0, None
        self._cmd, self._engaged = (0.0, 0.0), False
        ph = self.cfg.physics
        bc.setGravity(0, 0, -ph.gravity_m_s2)
        bc.setPhysicsEngineParameter(
            numSolverIterations=ph.solver_iterations, deterministicOverlappingPairs=1
        )
        self._build_field()
        self._build_ball()
        self._build_robot()
        st = self.cfg.start
        if st.mode == "fixed":
            x, y, yaw = st.robot
            self.place_robot(x, y, math.radians(yaw))
            self.place_ball(*st.ball)
        else:
            self.place_random()
        # The whole physics state at the start, so that an episode can begin from
        # exactly it (contacts, wheel angles and all): same start, same episode.
        self._start_state = bc.saveState()
        log.info(
            "sim world up: field %.1f x %.1f m, seed %d, omni views %d x %dx%d (%.0f x %.0f deg)",
            self.cfg.field.length_m,
            self.cfg.field.width_m,
            self.seed,
            self._omni.n,
            self._omni.view_w,
            self._omni.view_h,
            self._omni.hfov_deg,
            self._omni.vfov_deg,
        )

    @_locked
    def close(self) -> None:
        if self._bc is not None:
            try:
                self._bc.disconnect()
            finally:
                self._bc = None

    def __enter__(self) -> SimWorld:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _client(self) -> _Bullet:
        if self._bc is None:
            raise NotConnectedError("sim world is not connected; call connect() first")
        return self._bc

    # -- building -------------------------------------------------------------------
    def _static_box(self, half: list[float], pos: list[float], rgb: Sequence[float]) -> int:
        bc = self._client()
        col = bc.createCollisionShape(p.GEOM_BOX, halfExtents=half)
        vis = bc.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=_rgba(rgb))
        body: int = bc.createMultiBody(0, col, vis, pos)
        return body

    def _build_field(self) -> None:
        f, g = self.cfg.field, self.cfg.goal
        hl, hw, t, h = (
            f.length_m / 2,
            f.width_m / 2,
            f.wall_thickness_m,
            f.wall_height_m,
        )
        self.floor_id = self._static_box([hl + 2 * t, hw + 2 * t, 0.05], [0, 0, -0.05], f.floor_rgb)
        walls = [
            ([t / 2, hw + t, h / 2], [hl + t / 2, 0, h / 2]),
            ([t / 2, hw + t, h / 2], [-hl - t / 2, 0, h / 2]),
            ([hl, t / 2, h / 2], [0, hw + t / 2, h / 2]),
            ([hl, t / 2, h / 2], [0, -hw - t / 2, h / 2]),
        ]
        self.wall_ids = [self._static_box(half, pos, f.wall_rgb) for half, pos in walls]
        d = g.depth_m
        self.goal_id = self._static_box(
            [d / 2, g.width_m / 2, g.height_m / 2],
            [hl - d / 2, 0, g.height_m / 2],
            g.rgb,
        )
        bc = self._client()
        for body in [self.floor_id, *self.wall_ids, self.goal_id]:
            bc.changeDynamics(body, -1, lateralFriction=f.friction, restitution=f.restitution)

    def _build_ball(self) -> None:
        b, bc = self.cfg.ball, self._client()
        col = bc.createCollisionShape(p.GEOM_SPHERE, radius=b.radius_m)
        vis = bc.createVisualShape(p.GEOM_SPHERE, radius=b.radius_m, rgbaColor=_rgba(b.rgb))
        self.ball_id = bc.createMultiBody(b.mass_kg, col, vis, [0, 0, b.radius_m])
        bc.changeDynamics(
            self.ball_id,
            -1,
            lateralFriction=b.lateral_friction,
            rollingFriction=b.rolling_friction,
            restitution=b.restitution,
        )

    def _build_robot(self) -> None:
        r, bc = self.cfg.robot, self._client()
        half = [r.body_length_m / 2, r.body_width_m / 2, r.body_height_m / 2]
        body_col = bc.createCollisionShape(p.GEOM_BOX, halfExtents=half)
        body_vis = bc.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=_rgba(r.rgb))
        # Cylinders lie along local z: turn them so the axle is along y.
        axle = p.getQuaternionFromEuler([math.pi / 2, 0, 0])
        wr, ww = r.wheel_radius_m, r.wheel_width_m
        # A sphere touches the floor at one point under the axle: cylinder contacts in
        # Bullet jump between edge points and make a symmetric robot veer.
        wheel_col = bc.createCollisionShape(p.GEOM_SPHERE, radius=wr)
        wheel_vis = bc.createVisualShape(
            p.GEOM_CYLINDER,
            radius=wr,
            length=ww,
            visualFrameOrientation=axle,
            rgbaColor=[0.1, 0.1, 0.1, 1],
        )
        cr = r.caster_radius_m
        caster_col = bc.createCollisionShape(p.GEOM_SPHERE, radius=cr)
        caster_vis = bc.createVisualShape(p.GEOM_SPHERE, radius=cr, rgbaColor=[0.3, 0.3, 0.3, 1])
        zb = self._base_z
        wheel_z, caster_z = wr - zb, cr - zb
        ty, cx = r.track_m / 2, r.caster_offset_m
        self.robot_id = bc.createMultiBody(
            baseMass=r.mass_kg,
            baseCollisionShapeIndex=body_col,
            baseVisualShapeIndex=body_vis,
            basePosition=[0, 0, zb],
            linkMasses=[
                r.wheel_mass_kg,
                r.wheel_mass_kg,
                r.caster_mass_kg,
                r.caster_mass_kg,
            ],
            linkCollisionShapeIndices=[wheel_col, wheel_col, caster_col, caster_col],
            linkVisualShapeIndices=[wheel_vis, wheel_vis, caster_vis, caster_vis],
            linkPositions=[
                [0, ty, wheel_z],
                [0, -ty, wheel_z],
                [cx, 0, caster_z],
                [-cx, 0, caster_z],
            ],
            linkOrientations=[[0, 0, 0, 1]] * 4,
            linkInertialFramePositions=[[0, 0, 0]] * 4,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 4,
            linkParentIndices=[0, 0, 0, 0],
            linkJointTypes=[p.JOINT_REVOLUTE, p.JOINT_REVOLUTE, p.JOINT_FIXED, p.JOINT_FIXED],
            # Positive rotation about +y rolls a wheel forward (+x): robot-forward is positive.
            linkJointAxis=[[0, 1, 0]] * 4,
        )
        self.wheel_joints = (0, 1)  # left, right
        for link in self.wheel_joints:
            bc.changeDynamics(
                self.robot_id,
                link,
                lateralFriction=r.wheel_friction,
                rollingFriction=0.0,
                spinningFriction=0.0,
            )
            bc.changeDynamics(self.robot_id, link, linearDamping=0.0, angularDamping=0.0)
        for link in (2, 3):  # casters slide freely in every direction
            bc.changeDynamics(
                self.robot_id, link, lateralFriction=0.0, rollingFriction=0.0, spinningFriction=0.0
            )
        # Torque control needs PyBullet's default velocity motors off.
        bc.setJointMotorControlArray(
            self.robot_id, list(self.wheel_joints), p.VELOCITY_CONTROL, forces=[0.0, 0.0]
        )
        bc.setCollisionFilterPair(self.robot_id, self.floor_id, -1, -1, 0)  # chassis never scrapes

    # -- drive ----------------------------------------------------------------------
    def set_wheel_torques(self, left_nm: float, right_nm: float) -> None:
        """Command wheel torques (N m, positive drives forward). They act while the
        motors are engaged, up to the motor's torque-speed line (world.toml [robot])."""
        cmd = (float(left_nm), float(right_nm))
        if not all(math.isfinite(t) for t in cmd):
            raise InvalidCommandError(
                f"wheel torques must be finite, got {left_nm!r}, {right_nm!r}"
            )
        self._cmd = cmd

    def set_wheels_engaged(self, on: bool) -> None:
        """Engage the motors (torque acts) or idle them (no torque, wheels free)."""
        self._engaged = bool(on)
        if not on:
            self._cmd = (0.0, 0.0)

    @property
    def wheels_engaged(self) -> bool:
        return self._engaged

    @_locked
    def wheel_states(self) -> tuple[WheelSample, WheelSample]:
        """(left, right): angle rad, velocity rad/s (positive forward), commanded torque N m."""
        bc = self._client()
        js = bc.getJointStates(self.robot_id, list(self.wheel_joints))
        cmd = self._cmd if self._engaged else (0.0, 0.0)
        return (WheelSample(js[0][0], js[0][1], cmd[0]), WheelSample(js[1][0], js[1][1], cmd[1]))

    def _motor_torques(self, velocities: tuple[float, float]) -> list[float]:
        r = self.cfg.robot
        tmax, wfree, visc = (
            r.motor_max_torque_nm,
            r.motor_free_speed_rad_s,
            r.wheel_viscous_nm_s,
        )
        out = []
        for cmd, w in zip(self._cmd, velocities, strict=True):
            tau = 0.0
            if self._engaged:
                tau = min(max(cmd, -tmax), tmax)
                if tau * w > 0:  # driving with the motion: the torque-speed line caps it
                    cap = tmax * max(0.0, 1.0 - abs(w) / wfree)
                    tau = math.copysign(min(abs(tau), cap), tau)
            out.append(tau - visc * w)
        return out

    @_locked
    def step(self, period_s: float) -> None:
        """Advance physics by ``period_s`` seconds, in equal substeps no longer than
        ``[physics] max_substep_s``. Physics only; nothing is rendered."""
        if not (math.isfinite(period_s) and period_s > 0):
            raise ConfigError(f"step period must be a positive number of seconds, got {period_s!r}")
        bc = self._client()
        n = max(1, math.ceil(period_s / self.cfg.physics.max_substep_s - 1e-9))
        dt = period_s / n
        if dt != self._substep_s:
            bc.setTimeStep(dt)
            self._substep_s = dt
        joints = list(self.wheel_joints)
        for _ in range(n):
            js = bc.getJointStates(self.robot_id, joints)
            forces = self._motor_torques((js[0][1], js[1][1]))
            # TORQUE_CONTROL forces last one stepSimulation: set them every substep.
            bc.setJointMotorControlArray(self.robot_id, joints, p.TORQUE_CONTROL, forces=forces)
            bc.stepSimulation()
        self._time_ns += round(period_s * 1e9)

    # -- placing --------------------------------------------------------------------
    def _check_inside(self, what: str, x: float, y: float, clearance: float) -> None:
        f = self.cfg.field
        hl, hw = f.length_m / 2 - clearance, f.width_m / 2 - clearance
        if not (all(math.isfinite(v) for v in (x, y)) and abs(x) <= hl and abs(y) <= hw):
            raise ConfigError(
                f"{what} at ({x}, {y}) is outside the field: |x| <= {hl:.2f} "
                f"and |y| <= {hw:.2f} m keep it clear of the walls"
            )

    def robot_radius_m(self) -> float:
        r = self.cfg.robot
        return math.hypot(r.body_length_m / 2, r.track_m / 2 + r.wheel_width_m / 2)

    @_locked
    def place_robot(self, x: float, y: float, yaw: float) -> None:
        """Put the robot at world (x, y) metres facing ``yaw`` radians, at rest."""
        x, y, yaw = float(x), float(y), float(yaw)
        if not math.isfinite(yaw):
            raise ConfigError(f"robot yaw must be finite, got {yaw!r}")
        self._check_inside("robot", x, y, self.robot_radius_m())
        bc = self._client()
        bc.resetBasePositionAndOrientation(
            self.robot_id, [x, y, self._base_z], p.getQuaternionFromEuler([0, 0, yaw])
        )
        bc.resetBaseVelocity(self.robot_id, [0, 0, 0], [0, 0, 0])
        for j in self.wheel_joints:
            bc.resetJointState(self.robot_id, j, bc.getJointState(self.robot_id, j)[0], 0.0)

    @_locked
    def restore_start(self) -> None:
        """Put the whole world back to its state right after :meth:`connect` (robot,
        ball, wheels, contacts), torques off. Time keeps running."""
        self._client().restoreState(stateId=self._start_state)
        self._cmd, self._engaged = (0.0, 0.0), False

    #: the Python side of the world's state a step or a command changes
    _PY_STATE = ("_cmd", "_engaged", "_time_ns", "_substep_s")

    @_locked
    def save_state(self) -> tuple[int, tuple[Any, ...]]:
        """The whole world's state now (PyBullet's, contacts and all, and the commanded
        torques and the clock), for :meth:`restore_state`; free it with
        :meth:`discard_state`. A restore followed by the same calls gives the same
        bits as if nothing had happened in between (tests/sim_backend/test_snapshot.py)."""
        return self._client().saveState(), tuple(getattr(self, a) for a in self._PY_STATE)

    @_locked
    def restore_state(self, state: tuple[int, tuple[Any, ...]]) -> None:
        """Back to ``state`` (:meth:`save_state`); it stays valid until discarded."""
        sid, py = state
        self._client().restoreState(stateId=sid)
        for a, v in zip(self._PY_STATE, py, strict=True):
            setattr(self, a, v)

    @_locked
    def discard_state(self, state: tuple[int, tuple[Any, ...]]) -> None:
        """Free a :meth:`save_state`."""
        self._client().removeState(state[0])

    @_locked
    def place_ball(self, x: float, y: float) -> None:
        """Put the ball at rest on the floor at world (x, y) metres."""
        x, y = float(x), float(y)
        rad = self.cfg.ball.radius_m
        self._check_inside("ball", x, y, rad)
        bc = self._client()
        bc.resetBasePositionAndOrientation(self.ball_id, [x, y, rad], [0, 0, 0, 1])
        bc.resetBaseVelocity(self.ball_id, [0, 0, 0], [0, 0, 0])

    @_locked
    def place_random(self) -> None:
        """Robot and ball at random (from the world's seeded generator), apart from
        each other and the walls by ``[start] margin_m``."""
        f, m = self.cfg.field, self.cfg.start.margin_m
        rr, br = self.robot_radius_m(), self.cfg.ball.radius_m

        def draw(clear: float) -> tuple[float, float]:
            hl, hw = f.length_m / 2 - clear, f.width_m / 2 - clear
            return float(self._rng.uniform(-hl, hl)), float(self._rng.uniform(-hw, hw))

        x, y = draw(rr + m)
        self.place_robot(x, y, float(self._rng.uniform(-math.pi, math.pi)))
        for _ in range(100):
            bx, by = draw(br + m)
            if math.hypot(bx - x, by - y) > rr + br + m:
                break
        self.place_ball(bx, by)

    # -- truth ----------------------------------------------------------------------
    def _robot_pose(self) -> tuple[np.ndarray, np.ndarray]:
        pos, orn = self._client().getBasePositionAndOrientation(self.robot_id)
        return np.array(pos), np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)

    def goal_front_corners(self) -> np.ndarray:
        """4 x 3 world corners (metres) of the goal panel's face towards the field:
        bottom-left, bottom-right, top-right, top-left as seen from the field."""
        f, g = self.cfg.field, self.cfg.goal
        x = f.length_m / 2 - g.depth_m
        w, h = g.width_m / 2, g.height_m
        return np.array([[x, w, 0.0], [x, -w, 0.0], [x, -w, h], [x, w, h]])

    @_locked
    def ground_truth(self, vision: bool = False) -> dict[str, Any]:
        """Poses in the world frame: robot {x, y, yaw (rad)}, ball {x, y}, goal {x, y}
        (centre of the goal's face on the floor), time_s. With ``vision=True`` also
        ``vision[camera] = {visible, u, v, area_px}``: centroid (normalised to [0, 1]
        of width / height) and pixel area of the goal's visible part in each camera,
        and the same for the ball in ``vision_ball[camera]``, from a fresh segmentation
        render (slow; for tests and recording targets)."""
        bc = self._client()
        pos, orn = bc.getBasePositionAndOrientation(self.robot_id)
        yaw = p.getEulerFromQuaternion(orn)[2]
        ball = bc.getBasePositionAndOrientation(self.ball_id)[0]
        f, g = self.cfg.field, self.cfg.goal
        out: dict[str, Any] = {
            "time_s": self.sim_time_s,
            "robot": {"x": float(pos[0]), "y": float(pos[1]), "yaw": float(yaw)},
            "ball": {"x": float(ball[0]), "y": float(ball[1])},
            "goal": {"x": float(f.length_m / 2 - g.depth_m), "y": 0.0},
        }
        if vision:
            blobs = {name: self._blobs(name) for name in CAMERAS}
            out["vision"] = {name: blobs[name][self.goal_id] for name in CAMERAS}
            out["vision_ball"] = {name: blobs[name][self.ball_id] for name in CAMERAS}
        return out

    def _blobs(self, camera: str) -> dict[int, dict[str, Any]]:
        """Visible part of the goal and of the ball in ``camera``: body id -> blob."""
        seg = self.segmentation(camera)
        h, w = seg.shape
        out: dict[int, dict[str, Any]] = {}
        for body in (self.goal_id, self.ball_id):
            ii, jj = np.nonzero(seg == body)
            if ii.size == 0:
                out[body] = {"visible": False, "u": None, "v": None, "area_px": 0}
            else:
                out[body] = {
                    "visible": True,
                    "u": float((jj.mean() + 0.5) / w),
                    "v": float((ii.mean() + 0.5) / h),
                    "area_px": int(ii.size),
                }
        return out

    # -- cameras --------------------------------------------------------------------
    def camera_models(self) -> dict[str, CameraModel]:
        """The model each camera's frames carry (known before connect())."""
        return {"wide": self._wide, "omni": self._omni.model}

    @_locked
    def camera_pose(self, camera: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (metres) of a camera's centre of projection and its axes as
        rows (x right, y down, z forward; for the omni camera, robot x forward, y left,
        z up) in the world frame."""
        pos, rot = self._robot_pose()
        c = self.cfg.cameras
        if camera == "wide":
            off = np.array([c.wide.forward_m, 0.0, c.wide.height_m - self._base_z])
            axes = _camera_axes(0.0, math.radians(c.wide.tilt_deg)) @ rot.T
        elif camera == "omni":
            off = np.array([0.0, 0.0, c.omni.mirror_height_m - self._base_z])
            axes = rot.T.copy()
        else:
            raise ConfigError(f"no sim camera {camera!r}; known: {', '.join(CAMERAS)}")
        return pos + rot @ off, axes

    def _get_image(
        self, w: int, h: int, view: list[float], proj: list[float], segmentation: bool
    ) -> tuple[np.ndarray, np.ndarray | None]:
        rd = self.cfg.render
        flags = 0 if segmentation else p.ER_NO_SEGMENTATION_MASK
        _, _, rgba, _, seg = self._client().getCameraImage(
            w,
            h,
            view,
            proj,
            shadow=0,
            lightDirection=rd.light_direction,
            lightAmbientCoeff=rd.ambient,
            lightDiffuseCoeff=rd.diffuse,
            lightSpecularCoeff=rd.specular,
            renderer=p.ER_TINY_RENDERER,
            flags=flags,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3]
        return rgb, (np.asarray(seg).reshape(h, w) if segmentation else None)

    def _render_wide(self, segmentation: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        m, rd = self._wide, self.cfg.render
        eye, axes = self.camera_pose("wide")
        proj = _projection_matrix(m.width, m.height, m.fx, m.fy, rd.near_m, rd.far_m)
        return self._get_image(m.width, m.height, _view_matrix(eye, axes), proj, segmentation)

    def _render_omni_views(
        self, segmentation: bool = False
    ) -> tuple[np.ndarray, np.ndarray | None]:
        o, rd = self._omni, self.cfg.render
        eye, robot_axes = self.camera_pose("omni")
        proj = _projection_matrix(o.view_w, o.view_h, o.fx, o.fy, rd.near_m, rd.far_m)
        rgbs: list[np.ndarray] = []
        segs: list[Any] = []  # arrays, or None each when not segmentation
        for k in range(o.n):
            axes = o.axes[k] @ robot_axes  # view axes from the robot frame to the world
            rgb, seg = self._get_image(
                o.view_w, o.view_h, _view_matrix(eye, axes), proj, segmentation
            )
            rgbs.append(rgb)
            segs.append(seg)
        atlas = np.ascontiguousarray(np.concatenate(rgbs, axis=1))
        return atlas, (np.concatenate(segs, axis=1) if segmentation else None)

    @_locked
    def render_overview(self, width: int = 640, height: int = 400) -> np.ndarray:
        """A bird's-eye view of the whole field from above its -x, -y corner (for
        documentation and debugging), H x W x 3 uint8 RGB."""
        f, rd = self.cfg.field, self.cfg.render
        target = np.array([0.3, 0.0, 0.0])
        eye = np.array([-0.45 * f.length_m, -0.9 * f.width_m, 0.8 * f.length_m])
        z = (target - eye) / np.linalg.norm(target - eye)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        axes = np.stack([x, np.cross(z, x), z])
        fy = (height / 2) / math.tan(math.radians(22))
        proj = _projection_matrix(width, height, fy, fy, rd.near_m, 4 * rd.far_m)
        return np.ascontiguousarray(
            self._get_image(width, height, _view_matrix(eye, axes), proj, False)[0]
        )

    @_locked
    def segmentation(self, camera: str) -> np.ndarray:
        """H x W int32 PyBullet body id seen at each pixel of ``camera`` (-1: nothing,
        or outside the omni mirror), aligned pixel for pixel with :meth:`render`.
        Bodies: ``goal_id``, ``ball_id``, ``robot_id``, ``floor_id``, ``wall_ids``.
        Costs a render; for tests and ground truth."""
        if camera == "wide":
            seg = self._render_wide(segmentation=True)[1]
            assert seg is not None
            return seg.astype(np.int32)
        if camera == "omni":
            seg = self._render_omni_views(segmentation=True)[1]
            assert seg is not None
            return self._omni.remap_ids(seg)
        raise ConfigError(f"no sim camera {camera!r}; known: {', '.join(CAMERAS)}")

    @_locked
    def render(self, camera: str) -> np.ndarray:
        """The camera's current image, H x W x 3 uint8 RGB."""
        if camera == "wide":
            return np.ascontiguousarray(self._render_wide()[0])
        if camera == "omni":
            return self._omni.remap(self._render_omni_views()[0])
        raise ConfigError(f"no sim camera {camera!r}; known: {', '.join(CAMERAS)}")


def world_from_path(path: str | Path | None, seed: int) -> SimWorld:
    """A (not yet connected) world from a world file (None / "" = the default)."""
    return SimWorld(load_world(path), seed)
