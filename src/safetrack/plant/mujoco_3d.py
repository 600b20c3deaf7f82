"""A flying robot's translational dynamics and a 3-D world in MuJoCo (``physics: mujoco`` with
an ``lti`` robot whose constrained outputs are a double integrator in R³, e.g. forest3d).

The world's primitives are MJCF geoms: spheres, boxes (with their rotation) and vertical
cylinders. Triangle meshes are refused: MuJoCo collides and measures distances to a mesh's
convex hull, which is not the mesh a world file gives. The robot is a sphere of the footprint's
radius (1.5 kg, a small quadrotor) on three slide joints under gravity, driven by three force
motors: the motor controller asks for m̂·u plus the hover thrust m̂·g (m̂ the believed mass, here
the true one), each force limited to 1.5 × what the acceleration limit needs. Air drag is
viscous damping c on each joint (isotropic, so the acceleration error is c·‖v‖/m ≤ c·v̄/m:
:func:`identified_drag`, what the certificate is told as ``robot.disturbance``). The 3-D range
sensor casts MuJoCo's rays (``mj_multiRay``) and the true clearance is MuJoCo's geometry
(``mj_geomDistance`` from a probe). The state is the LTI model's, [x, ẋ, y, ẏ, z, ż]: the
joints' positions and velocities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from safetrack.errors import InvalidParameterError
from safetrack.plant.base import LinearPlant, planar_limits
from safetrack.plant.mujoco_omni import (
    OBSTACLE_GROUP,
    PROBE_MJCF,
    ROBOT_GROUP,
    MujocoScene,
    SceneWorld,
    _f,
    slide_period,
)
from safetrack.world.three_d import World3D

GRAVITY = 9.81


@dataclass(frozen=True)
class MujocoFlyerParams:
    """The flying robot's mass [kg] and air drag [N·s/m] per joint."""

    mass: float = 1.5
    drag: float = 0.02


def _quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """MJCF's (w, x, y, z) of a rotation matrix."""
    x, y, z, w = Rotation.from_matrix(np.asarray(rotation, dtype=float)).as_quat()
    return float(w), float(x), float(y), float(z)


def world3d_mjcf(world: World3D) -> str:
    """The world's primitives as MJCF geoms (meshes refused: module doc)."""
    if len(world.triangles):
        raise InvalidParameterError(
            "physics",
            "mujoco measures a mesh by its convex hull, not the world file's mesh",
            "mujoco",
            "use primitives (spheres, boxes, cylinders), or physics: safetrack for meshes",
        )
    group = f'group="{OBSTACLE_GROUP}" contype="1" conaffinity="1"'
    geoms = []
    for n, (c, r) in enumerate(zip(world.sphere_centers, world.sphere_radii, strict=True)):
        geoms.append(
            f'<geom name="sphere{n}" type="sphere" pos="{_f(c[0])} {_f(c[1])} {_f(c[2])}" '
            f'size="{_f(r)}" {group}/>'
        )
    boxes = zip(world.box_centers, world.box_half_extents, world.box_rotations, strict=True)
    for n, (c, h, R) in enumerate(boxes):
        q = " ".join(_f(v) for v in _quaternion(R))
        geoms.append(
            f'<geom name="box{n}" type="box" pos="{_f(c[0])} {_f(c[1])} {_f(c[2])}" quat="{q}" '
            f'size="{_f(h[0])} {_f(h[1])} {_f(h[2])}" {group}/>'
        )
    cylinders = zip(world.cylinder_axes, world.cylinder_radii, world.cylinder_z, strict=True)
    for n, (c, r, (z0, z1)) in enumerate(cylinders):
        geoms.append(
            f'<geom name="cylinder{n}" type="cylinder" '
            f'pos="{_f(c[0])} {_f(c[1])} {_f(0.5 * (z0 + z1))}" '
            f'size="{_f(r)} {_f(0.5 * (z1 - z0))}" {group}/>'
        )
    return "\n".join(geoms)


def flyer_scene_mjcf(
    world: World3D, plant: LinearPlant, footprint: float, params: MujocoFlyerParams, timestep: float
) -> str:
    """The MJCF model: the obstacles, the robot on three slide joints with force motors under
    gravity, and a probe for distances (no floor: the world's own ground, if any, is a box)."""
    radius = max(footprint, 0.05)
    accel = plant.acceleration_limit if math.isfinite(plant.acceleration_limit) else 10.0
    force = 1.5 * params.mass * (accel + GRAVITY)
    joint = f'damping="{_f(params.drag)}"'
    return f"""<mujoco model="safetrack-flyer">
  <option timestep="{_f(timestep)}" integrator="RK4" gravity="0 0 {-GRAVITY}"/>
  <worldbody>
    {world3d_mjcf(world)}
    {PROBE_MJCF}
    <body name="robot" pos="0 0 0">
      <joint name="x" type="slide" axis="1 0 0" {joint}/>
      <joint name="y" type="slide" axis="0 1 0" {joint}/>
      <joint name="z" type="slide" axis="0 0 1" {joint}/>
      <geom name="body" type="sphere" size="{_f(radius)}" mass="{_f(params.mass)}"
            group="{ROBOT_GROUP}" contype="2" conaffinity="1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="fx" joint="x" ctrllimited="true" ctrlrange="{_f(-force)} {_f(force)}"/>
    <motor name="fy" joint="y" ctrllimited="true" ctrlrange="{_f(-force)} {_f(force)}"/>
    <motor name="fz" joint="z" ctrllimited="true" ctrlrange="{_f(-force)} {_f(force)}"/>
  </actuator>
</mujoco>"""


def build_flyer_scene(
    world: World3D, plant: LinearPlant, footprint: float, params: MujocoFlyerParams, timestep: float
) -> MujocoScene:
    """Compile the MJCF of :func:`flyer_scene_mjcf`."""
    return MujocoScene.compile(flyer_scene_mjcf(world, plant, footprint, params, timestep), world)


@dataclass(frozen=True, eq=False)
class MujocoWorld3D(SceneWorld):
    """The true 3-D world as MuJoCo sees it: rays by ``mj_multiRay`` along given directions,
    signed distances by ``mj_geomDistance`` from a probe point to every obstacle geom."""

    scene: MujocoScene
    dimension = 3

    def raycast(self, origin: np.ndarray, directions: np.ndarray, max_range: float) -> np.ndarray:
        return self.scene.cast(origin, directions, max_range)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=float)
        return self.scene.distances(pts.reshape(-1, 3)).reshape(pts.shape[:-1])


@dataclass(frozen=True, eq=False)
class MujocoFlyerPlant:
    """The 3-D double integrator simulated by MuJoCo (module doc); everything else — the LTI
    model, its limits, the disturbance the certificate is told — is the wrapped plant's."""

    plant: LinearPlant
    scene: MujocoScene
    params: MujocoFlyerParams
    disturbance: float

    def __getattr__(self, name: str) -> Any:
        return getattr(object.__getattribute__(self, "plant"), name)

    def model_state(self, state: np.ndarray) -> np.ndarray:
        return state

    def compiled_period(self) -> None:
        return None

    def period_integrator(self, design: Any, k_g: float, dt: float, substeps: int) -> Any:
        """One control period of ``substeps`` MuJoCo steps; at each, the regulator's (or the
        held) u as forces m̂·u plus the hover thrust."""
        mass = self.params.mass
        hover = np.array([0.0, 0.0, mass * GRAVITY])
        vmax, amax = self.plant.speed_limit, self.plant.acceleration_limit

        def actuate(data: Any, state: np.ndarray, u: np.ndarray, push: Any) -> None:
            # The robot's own limits, as the safetrack plant applies them.
            a = planar_limits(state[[1, 3, 5]], u[:3].copy(), vmax, amax)
            data.ctrl[:] = mass * a + hover

        return slide_period(self.scene, design, k_g, dt, substeps, self.plant.input_limit, actuate)


def identified_drag(plant: LinearPlant, params: MujocoFlyerParams) -> float:
    """The air drag's acceleration error bound c·v̄/m [m/s²] (isotropic damping: exact)."""
    speed = plant.speed_limit if math.isfinite(plant.speed_limit) else 2.0
    return params.drag * speed / params.mass


__all__ = [
    "MujocoFlyerParams",
    "MujocoFlyerPlant",
    "MujocoWorld3D",
    "build_flyer_scene",
    "identified_drag",
    "world3d_mjcf",
]
