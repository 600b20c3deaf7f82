"""The differential drive as a wheeled multibody in MuJoCo (``physics: mujoco`` with
``robot.model: diffdrive``; extra ``mujoco``).

A Jackal-like robot no one on this team wrote the dynamics of: a chassis on a free joint (a box
of the body's length and width, 17 kg by default), two driven wheels on hinges at the axle's
ends (radius 0.098 m, their own mass and inertia; the tyre touches the floor as a sphere of that
radius with friction μ = 1, one contact point, stiffened contacts), and two casters under the
front and the rear of the chassis (massless frictionless spheres, so that the chassis stays
level without a third driven contact). Tyres and casters touch the floor only; obstacles meet
the chassis box, which the certified body's discs cover. Each wheel's motor is a torque
actuator with a torque limit; the motor controller turns the wheel accelerations the look-ahead
feedback law asks for (:func:`~safetrack.plant.diffdrive.wheel_accelerations`) into torques
through the robot's believed mass and inertia, and cuts a wheel's torque at its top speed and at
the torque limit, as the safetrack plant's motors cut the acceleration
(:func:`~safetrack.plant.diffdrive._motors`). The wheels' rolling resistance is viscous damping
on their hinges. The lidar, the true clearance and the contacts are MuJoCo's
(:class:`~safetrack.plant.mujoco_omni.MujocoWorld`).

The mass, inertia and geometry (module constants and :class:`MujocoDiffDriveParams`):
chassis box L × W × 0.2 m at mass m_c = 17 kg, yaw inertia m_c(L² + W²)/12; wheels 0.5 kg,
radius 0.098 m, width 0.04 m (J = ½·m·r² about the hinge); casters massless spheres of radius
0.04 m. What the certificate must absorb is the rolling resistance (c·v/r² per wheel: bounded
by :func:`identified_diffdrive_disturbance`) and whatever the contacts do that the rigid model
does not (measured by ``benchmarks/mujoco_sysid.py --robot diffdrive``).

The simulated state is MuJoCo's own: x = [qpos (chassis position, quaternion, two wheel
angles), qvel (chassis linear velocity in the world frame, angular velocity in its own frame,
two wheel rates)], 17 numbers; the LTI model's state is the look-ahead point's
[pₓ, ṗₓ, p_y, ṗ_y] computed from it (:meth:`MujocoDiffDrivePlant.model_state`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.plant.diffdrive import DiffDrivePlant, wheel_accelerations
from safetrack.plant.mujoco_omni import (
    LIDAR_HEIGHT,
    OBSTACLE_GROUP,
    PROBE_MJCF,
    ROBOT_GROUP,
    MujocoScene,
    _f,
    input_at,
    require_mujoco,
    world_mjcf,
)
from safetrack.world import RasterWorld, World

#: The chassis' height [m] and the casters' radius [m] (massless contacts: the chassis'
#: explicit inertial holds the mass, so the motor model's mass and inertia are the true ones).
CHASSIS_HEIGHT = 0.2
CASTER_RADIUS = 0.04
WHEEL_WIDTH = 0.04
#: qpos: chassis position (3), quaternion (4), wheel angles (right, left); qvel: linear (3),
#: angular (3, chassis frame), wheel rates (right, left).
NQ, NV = 9, 8


@dataclass(frozen=True)
class MujocoDiffDriveParams:
    """The multibody's physical parameters (the certificate's limits stay the robot's wheel
    limits): chassis mass [kg], wheel radius [m] and mass [kg], wheel–ground friction, rolling
    resistance as hinge damping [N·m·s/rad], and the wheel torque limit [N·m] (None: 1.5 × what
    the wheel acceleration limit needs)."""

    chassis_mass: float = 17.0
    wheel_radius: float = 0.098
    wheel_mass: float = 0.5
    friction: float = 1.0
    rolling_damping: float = 0.001
    torque_limit: float | None = None

    def __post_init__(self) -> None:
        for key in ("chassis_mass", "wheel_radius", "wheel_mass", "friction"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise InvalidParameterError(
                    f"mujoco.{key}", "must be a positive finite number", value, "e.g. the default"
                )
        if not (math.isfinite(self.rolling_damping) and self.rolling_damping >= 0):
            raise InvalidParameterError(
                "mujoco.rolling_damping", "must be a finite number >= 0", self.rolling_damping, ""
            )


def _inertia(plant: DiffDrivePlant, params: MujocoDiffDriveParams) -> tuple[float, float]:
    """(total mass, yaw inertia about the axle centre) of the chassis and the wheels."""
    p = plant.params
    length, width, b = p.body_length, p.body_width, p.wheel_base
    r, mw = params.wheel_radius, params.wheel_mass
    chassis = params.chassis_mass * (length * length + width * width) / 12.0
    wheels = 2.0 * (mw * (0.5 * b) ** 2 + mw * (3.0 * r * r + WHEEL_WIDTH**2) / 12.0)
    mass = params.chassis_mass + 2.0 * mw
    return mass, chassis + wheels


def torque_limit(plant: DiffDrivePlant, params: MujocoDiffDriveParams) -> float:
    """The wheel torque limit [N·m]: given, or 1.5 × what the wheel acceleration limit needs
    when one wheel accelerates the whole robot's share (m/2 + I/b²)·a·r + J·a/r, doubled."""
    if params.torque_limit is not None:
        return params.torque_limit
    mass, yaw = _inertia(plant, params)
    a, r, b = plant.params.max_wheel_acceleration, params.wheel_radius, plant.params.wheel_base
    wheel = 0.5 * params.wheel_mass * r * r
    return 1.5 * ((0.5 * mass + 2.0 * yaw / (b * b)) * a * r + wheel * a / r)


def diffdrive_scene_mjcf(
    world: World | RasterWorld,
    plant: DiffDrivePlant,
    params: MujocoDiffDriveParams,
    timestep: float,
) -> str:
    """The MJCF model: floor, obstacles, the chassis on a free joint with its wheels and
    casters, torque motors on the wheels, the lidar site and the distance probe."""
    p = plant.params
    half_l, half_w, half_h = 0.5 * p.body_length, 0.5 * p.body_width, 0.5 * CHASSIS_HEIGHT
    r, b = params.wheel_radius, p.wheel_base
    mc = params.chassis_mass
    # Explicit inertials: the chassis box's own, each wheel a cylinder about its hinge.
    ixx = mc * (p.body_width**2 + CHASSIS_HEIGHT**2) / 12.0
    iyy = mc * (p.body_length**2 + CHASSIS_HEIGHT**2) / 12.0
    izz = mc * (p.body_length**2 + p.body_width**2) / 12.0
    mw = params.wheel_mass
    w_axis = 0.5 * mw * r * r
    w_side = mw * (3.0 * r * r + WHEEL_WIDTH**2) / 12.0
    tau = torque_limit(plant, params)
    # The chassis' bottom clears the floor; its box is what obstacles touch.
    z_chassis = r  # the body frame's origin at the axle's height
    chassis_bottom = CASTER_RADIUS * 2.0 - z_chassis
    box_z = chassis_bottom + half_h
    x_caster = half_l - CASTER_RADIUS
    assets, geoms = world_mjcf(world)
    robot = f'group="{ROBOT_GROUP}" contype="2" conaffinity="1"'
    # Tyres and casters touch the floor only: a tyre's sphere sticks 5 cm out of the certified
    # body's discs (a real tyre is a 4 cm disc inside the body), so obstacles meet the chassis.
    floor_only = f'group="{ROBOT_GROUP}" contype="2" conaffinity="0"'
    # A contact takes the condim and friction of its higher-priority geom: the casters'.
    caster = f'type="sphere" size="{_f(CASTER_RADIUS)}" condim="1" priority="1" {floor_only}'
    # The tyre's contact as a sphere of the wheel's radius: one contact point under the hub (a
    # cylinder's rim gives two, across its width, that scrub when the robot turns).
    wheel = (
        f'type="sphere" size="{_f(r)}" friction="{_f(params.friction)} 0.005 0.0001" '
        f'solref="{_f(2.0 * timestep)} 1" {floor_only}'
    )
    damping = _f(params.rolling_damping)
    return f"""<mujoco model="safetrack-diffdrive">
  <option timestep="{_f(timestep)}" integrator="implicitfast" gravity="0 0 -9.81"
          noslip_iterations="20"/>
  <asset>{assets}</asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" contype="1" conaffinity="2" group="0"
          friction="1 0.005 0.0001" solref="{_f(2.0 * timestep)} 1"/>
    {geoms}
    {PROBE_MJCF}
    <body name="robot" pos="0 0 {_f(z_chassis)}">
      <freejoint name="base"/>
      <inertial pos="0 0 0" mass="{_f(mc)}" diaginertia="{_f(ixx)} {_f(iyy)} {_f(izz)}"/>
      <geom name="body" type="box" pos="0 0 {_f(box_z)}"
            size="{_f(half_l)} {_f(half_w)} {_f(half_h)}" mass="0" {robot}/>
      <geom name="caster_front" pos="{_f(x_caster)} 0 {_f(CASTER_RADIUS - z_chassis)}"
            mass="0" {caster}/>
      <geom name="caster_rear" pos="{_f(-x_caster)} 0 {_f(CASTER_RADIUS - z_chassis)}"
            mass="0" {caster}/>
      <site name="lidar" pos="0 0 {_f(LIDAR_HEIGHT - z_chassis)}"/>
      <body name="wheel_right" pos="0 {_f(-0.5 * b)} 0">
        <joint name="right" type="hinge" axis="0 1 0" damping="{damping}"/>
        <inertial pos="0 0 0" mass="{_f(mw)}" diaginertia="{_f(w_side)} {_f(w_axis)} {_f(w_side)}"/>
        <geom name="wheel_right" mass="0" {wheel}/>
      </body>
      <body name="wheel_left" pos="0 {_f(0.5 * b)} 0">
        <joint name="left" type="hinge" axis="0 1 0" damping="{damping}"/>
        <inertial pos="0 0 0" mass="{_f(mw)}" diaginertia="{_f(w_side)} {_f(w_axis)} {_f(w_side)}"/>
        <geom name="wheel_left" mass="0" {wheel}/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="right" joint="right" ctrllimited="true" ctrlrange="{_f(-tau)} {_f(tau)}"/>
    <motor name="left" joint="left" ctrllimited="true" ctrlrange="{_f(-tau)} {_f(tau)}"/>
  </actuator>
</mujoco>"""


def build_diffdrive_scene(
    world: World | RasterWorld,
    plant: DiffDrivePlant,
    params: MujocoDiffDriveParams,
    timestep: float,
) -> MujocoScene:
    """Compile the MJCF of :func:`diffdrive_scene_mjcf`."""
    return MujocoScene.compile(diffdrive_scene_mjcf(world, plant, params, timestep), world)


def _yaw(quaternion: np.ndarray) -> float:
    w, x, y, z = quaternion
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _yaw_rate(quaternion: np.ndarray, omega: np.ndarray) -> float:
    """The world-frame z component of an angular velocity ``omega`` given in the body frame of
    ``quaternion`` (the third row of its rotation matrix times ``omega``)."""
    w, x, y, z = quaternion
    return (
        2.0 * (x * z - w * y) * omega[0]
        + 2.0 * (y * z + w * x) * omega[1]
        + (1.0 - 2.0 * (x * x + y * y)) * omega[2]
    )


@dataclass(frozen=True, eq=False)
class MujocoDiffDrivePlant(DiffDrivePlant):
    """The differential drive simulated by MuJoCo (module doc). Its limits, body and LTI
    model are the :class:`DiffDrivePlant`'s; the state is MuJoCo's (17 numbers), so a period is
    a pure function of it and the input."""

    scene: Any = None
    physics: MujocoDiffDriveParams = field(default_factory=MujocoDiffDriveParams)

    def _axle(self, x: np.ndarray) -> tuple[float, float, float, float, float, float]:
        """(x, y, θ, ẋ, ẏ, θ̇) of the axle centre from the MuJoCo state."""
        quat = x[3:7]
        rate = _yaw_rate(quat, x[NQ + 3 : NQ + 6])
        return x[0], x[1], _yaw(quat), x[NQ], x[NQ + 1], rate

    def _look_ahead(self, x: np.ndarray) -> tuple[np.ndarray, float, float, float]:
        """(the look-ahead point's [pₓ, ṗₓ, p_y, ṗ_y], θ, the axle's forward speed, θ̇): p =
        c + ℓh(θ), ṗ = ċ + ℓθ̇·n(θ), from one reading of the state."""
        cx, cy, theta, vx, vy, rate = self._axle(np.asarray(x, dtype=float))
        ell = self.body.lookahead
        c, s = math.cos(theta), math.sin(theta)
        z = np.array([cx + ell * c, vx - ell * rate * s, cy + ell * s, vy + ell * rate * c])
        return z, theta, c * vx + s * vy, rate

    def model_state(self, x: np.ndarray) -> np.ndarray:
        """The look-ahead point's [pₓ, ṗₓ, p_y, ṗ_y]."""
        return self._look_ahead(x)[0]

    def heading(self, x: np.ndarray) -> float:
        return float(self._axle(np.asarray(x, dtype=float))[2])

    def state_from_pose(self, x: float, y: float, theta: float) -> np.ndarray:
        """The MuJoCo state at rest with the axle centre at (x, y) and heading θ, settled on its
        tyres: placed at the wheel radius, a tyre only touches the floor and carries no load,
        so the first step would not drive (measured: no acceleration, then 2.8 m/s² too much);
        0.2 s of standing still lets the contacts take the weight."""
        state = np.zeros(NQ + NV)
        state[:3] = (x, y, self.physics.wheel_radius)
        state[3:7] = (math.cos(0.5 * theta), 0.0, 0.0, math.sin(0.5 * theta))
        if self.scene is None:
            return state
        mujoco = require_mujoco()
        m, d = self.scene.model, self.scene.dynamics
        d.qpos[:], d.qvel[:], d.ctrl[:] = state[:NQ], 0.0, 0.0
        for _ in range(max(1, round(0.2 / m.opt.timestep))):
            mujoco.mj_step(m, d)
        state[2] = d.qpos[2]  # the loaded height; pose and velocities as asked
        return state

    def initial_state(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=float)

    def estimated_state(self, x: np.ndarray, error: np.ndarray) -> np.ndarray:
        """The state as a pose estimate off by (Δx, Δy, Δθ) of the axle shows it (velocities
        from odometry, exact): the chassis moved and turned about its vertical axis."""
        seen = np.array(x, dtype=float)
        seen[0] += float(error[0])
        seen[1] += float(error[1])
        half = 0.5 * float(error[2])
        turn = np.array([math.cos(half), 0.0, 0.0, math.sin(half)])
        w1, x1, y1, z1 = turn
        w2, x2, y2, z2 = seen[3:7]
        seen[3:7] = (
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        )
        # ṗ (odometry) stays exact: the seen axle velocity is ṗ − ℓθ̇·n(θ̂). The angular
        # velocity is in the chassis frame: unchanged by a turn about z.
        _, _, theta, _, _, rate = self._axle(np.asarray(x, dtype=float))
        ell, seen_theta = self.body.lookahead, theta + float(error[2])
        seen[NQ] += ell * rate * (math.sin(seen_theta) - math.sin(theta))
        seen[NQ + 1] -= ell * rate * (math.cos(seen_theta) - math.cos(theta))
        return seen

    def diffdrive_states(self, states: np.ndarray) -> np.ndarray:
        """The differential drive's z = [pₓ, ṗₓ, p_y, ṗ_y, θ] of each MuJoCo state (rows): what
        records and replays read."""
        rows = np.atleast_2d(np.asarray(states, dtype=float))
        return np.array([[*self.model_state(r), self.heading(r)] for r in rows])

    def poses(self, states: np.ndarray) -> np.ndarray:
        rows = np.atleast_2d(np.asarray(states, dtype=float))
        return np.array([[r[0], r[1], _yaw(r[3:7])] for r in rows])

    def compiled_period(self) -> None:
        return None

    def derivative(self, state: np.ndarray, u: np.ndarray) -> np.ndarray:
        raise NotImplementedError("the MuJoCo robot is integrated by MuJoCo (period_integrator)")

    def period_integrator(self, design: Any, k_g: float, dt: float, substeps: int) -> Any:
        """One control period of ``substeps`` MuJoCo steps: at each, the feedback law's wheel
        accelerations for the regulator's (or the held) u, as torques through the believed
        mass and inertia, cut at the torque limit and at top speed; outputs [p, θ, the most a
        wheel's acceleration was cut (m/s²)] per step."""
        mujoco = require_mujoco()
        from safetrack.governor import governor_flow

        s = self.scene
        m, d = s.model, s.dynamics
        h = s.check_step(dt, substeps)
        pp, phys = self.params, self.physics
        ell, b, r = self.body.lookahead, pp.wheel_base, phys.wheel_radius
        mass, yaw_inertia = _inertia(self, phys)
        wheel_j = 0.5 * phys.wheel_mass * r * r
        tau_max = torque_limit(self, phys)
        v_max = pp.max_wheel_speed
        C = design.system.C
        body_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "robot")

        def torques(
            z: np.ndarray, theta: float, v: float, rate: float, u: np.ndarray
        ) -> tuple[np.ndarray, float]:
            want_r, want_l = wheel_accelerations(theta, z[1], z[3], u[0], u[1], ell, b)
            # What the motors give: each wheel's torque for its share of the robot's forward
            # and turning acceleration, cut at the torque limit and at top speed.
            a, alpha = 0.5 * (want_r + want_l), (want_r - want_l) / b
            force_sum, force_diff = mass * a, 2.0 * yaw_inertia * alpha / b
            out, cut = np.empty(2), 0.0
            for i, (want, sign) in enumerate(((want_r, 1.0), (want_l, -1.0))):
                torque = r * 0.5 * (force_sum + sign * force_diff) + wheel_j * want / r
                limited = min(max(torque, -tau_max), tau_max)
                speed = v + sign * 0.5 * b * rate
                if (speed >= v_max and limited > 0.0) or (speed <= -v_max and limited < 0.0):
                    limited = 0.0
                out[i] = limited
                if torque != 0.0:
                    cut = max(cut, abs(want) * abs(torque - limited) / abs(torque))
            return out, cut

        def step(
            x: np.ndarray,
            g: np.ndarray,
            g_bar: np.ndarray,
            u_held: np.ndarray | None = None,
            push: np.ndarray | None = None,
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            d.qpos[:] = x[:NQ]
            d.qvel[:] = x[NQ:]
            d.qacc_warmstart[:] = 0.0
            d.xfrc_applied[:] = 0.0
            outputs = np.empty((substeps, C.shape[0] + 2))
            state = np.array(x, dtype=float)
            z, theta, v, rate = self._look_ahead(state)
            for i in range(substeps):
                u = input_at(z, u_held, design, g, g_bar, k_g, i * h)
                ctrl, cut = torques(z, theta, v, rate, u)
                d.ctrl[:] = (ctrl[0], ctrl[1])
                if push is not None:
                    d.xfrc_applied[body_id, :2] = mass * np.asarray(push)[:2]
                mujoco.mj_step(m, d)
                s.count_contact(d)
                state = np.concatenate([d.qpos, d.qvel])
                z, theta, v, rate = self._look_ahead(state)  # for the output and the next step
                outputs[i, :2] = z[[0, 2]]
                outputs[i, 2] = theta
                outputs[i, 3] = cut
            return state, governor_flow(g, g_bar, k_g, dt), outputs

        return step


#: What the contacts do beyond the rigid model (the tyres' and casters' compliance) as an
#: acceleration error of the look-ahead point [m/s²]: ``benchmarks/mujoco_sysid.py --robot
#: diffdrive`` measured at most 0.061 m/s² in all at any physics step (braking from 1.5 m/s),
#: of which the rolling resistance's bound is 0.030; this allows 0.05 more.
CONTACT_ALLOWANCE = 0.05


def identified_diffdrive_disturbance(plant: DiffDrivePlant, params: MujocoDiffDriveParams) -> float:
    """A bound on the multibody's acceleration error of the look-ahead point [m/s²]: the
    rolling resistance — each wheel loses at most c·v̄/r² of force at top wheel speed v̄; with
    both the forward and the turning acceleration it makes (m and I/(b/2)² shares), the point's
    error is at most √(δa² + ℓ²δα²) with δa = 2F/m, δα = F·b/I — plus CONTACT_ALLOWANCE."""
    force = params.rolling_damping * plant.params.max_wheel_speed / params.wheel_radius**2
    mass, yaw_inertia = _inertia(plant, params)
    da = 2.0 * force / mass
    dalpha = force * plant.params.wheel_base / yaw_inertia
    return math.hypot(da, plant.body.lookahead * dalpha) + CONTACT_ALLOWANCE


__all__ = [
    "CONTACT_ALLOWANCE",
    "OBSTACLE_GROUP",
    "MujocoDiffDriveParams",
    "MujocoDiffDrivePlant",
    "build_diffdrive_scene",
    "diffdrive_scene_mjcf",
    "identified_diffdrive_disturbance",
    "torque_limit",
]
