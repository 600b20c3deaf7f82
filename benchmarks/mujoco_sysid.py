"""System identification of the MuJoCo omni robot against the certificate's model.

The certificate's model is a double integrator p̈ = u with an unknown input gain γ and an
additive disturbance ‖w‖ <= w̄ (docs/moving_governor.md, robust tube). This script drives
MuJoCo's robot (safetrack.plant.mujoco_omni) through a set of manoeuvres — accelerations at the
limit in 16 directions from rest and from top speed, braking, reversals, turning in place and
holding still — and fits, per physics step, p̈_true = γ·u + w: γ by least squares over all steps,
w̄ as the largest residual norm. It prints both with the bound the backend tells the
certificate (identified_disturbance: (c·v̄ + f)/m per joint, √2 for the plane) and the believed
gain (believed mass / true mass).

    python benchmarks/mujoco_sysid.py [--mass-error 0.2]
    python benchmarks/mujoco_sysid.py --robot diffdrive

``--robot diffdrive``: the wheeled multibody (safetrack.plant.mujoco_diffdrive) through
manoeuvres of its look-ahead point inside the wheel limits — accelerating along the heading at
2.7 m/s² from rest, braking, arcs of 2 m and 1 m radius left and right at 0.5, 1 and 1.5 m/s,
holding — and the largest ‖p̈_true − u‖ over every physics step in which the motors cut nothing,
against the bound the backend tells the certificate (identified_diffdrive_disturbance).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from safetrack.config import build, load_builtin
from safetrack.plant.mujoco_omni import MujocoParams, identified_disturbance


def manoeuvres(accel: float, speed: float, dt: float) -> list[tuple[str, np.ndarray, int]]:
    """(name, planar acceleration command, periods) in turn."""
    out = []
    for k in range(16):
        angle = 2 * math.pi * k / 16
        a = accel * np.array([math.cos(angle), math.sin(angle)])
        out.append((f"accelerate {k * 22.5:.0f}°", a, int(speed / accel / dt) + 20))
        out.append((f"brake {k * 22.5:.0f}°", -a, int(speed / accel / dt)))
        out.append((f"reverse {k * 22.5:.0f}°", -a, int(speed / accel / dt)))
        out.append(("coast", np.zeros(2), 20))
    out.append(("hold", np.zeros(2), 100))
    return out


def diffdrive_sysid() -> None:
    """The wheeled multibody's acceleration error against p̈ = u (module doc), per physics
    step."""
    from safetrack.campaigns.barn import barn_scenario
    from safetrack.plant.mujoco_diffdrive import identified_diffdrive_disturbance

    scenario = barn_scenario("../shared/data/barn/world_0.world", robot="diffdrive")
    data = scenario.model_dump(mode="json", exclude={"base_dir", "source"}, exclude_none=True)
    data["physics"] = "mujoco"
    data["world"] = {"circles": [{"center": [30.0, 30.0], "radius": 0.5}]}
    from safetrack.config import parse_scenario

    loop, x0 = build(parse_scenario(data, "sysid"))
    plant = loop.plant
    dt, substeps = loop.config.dt, loop.config.substeps
    h = dt / substeps
    # One physics step per call: the error at every step, not its mean over a period.
    physics_step = plant.period_integrator(loop.design, 0.0, h, 1)
    accel = 2.7  # about what the governor's budget reaches inside the wheel limits
    x = x0.copy()
    worst, worst_at, steps, cut_steps = 0.0, "", 0, 0
    errors = []

    def drive(name: str, command, periods: int) -> None:
        nonlocal x, worst, worst_at, steps, cut_steps
        for _ in range(periods):
            z, theta = plant.model_state(x), plant.heading(x)
            u = np.asarray(command(z, theta), dtype=float)  # held over the period
            for _ in range(substeps):
                z = plant.model_state(x)
                x_next, _, out = physics_step(x, z[[0, 2]], z[[0, 2]], u)
                z_next = plant.model_state(x_next)
                error = float(np.hypot(*((z_next[[1, 3]] - z[[1, 3]]) / h - u)))
                steps += 1
                if np.max(out[:, -1]) > 0.0:
                    cut_steps += 1
                else:
                    errors.append(error)
                    if error > worst:
                        worst, worst_at = error, name
                x = x_next

    def along(theta, a):
        return a * np.array([math.cos(theta), math.sin(theta)])

    def arc(z, theta, side, speed, radius):
        v = np.array([z[1], z[3]])
        n = np.array([-math.sin(theta), math.cos(theta)]) * side
        hold = 2.0 * (speed - float(np.hypot(*v))) * np.array([math.cos(theta), math.sin(theta)])
        return hold + (speed * speed / radius) * n

    drive("hold at rest", lambda z, t: np.zeros(2), 50)
    for speed in (0.5, 1.0, 1.5):
        drive(f"accelerate to {speed} m/s", lambda z, t: along(t, accel), int(speed / accel / dt))
        drive(f"cruise {speed} m/s", lambda z, t: np.zeros(2), 50)
        for side in (1.0, -1.0):
            for radius in (2.0, 1.0):
                drive(
                    f"arc {side:+.0f} r = {radius} m at {speed} m/s",
                    lambda z, t, s=side, v=speed, r=radius: arc(z, t, s, v, r),
                    100,
                )
        drive(f"brake from {speed} m/s", lambda z, t: along(t, -accel), int(speed / accel / dt))
        drive("settle", lambda z, t: np.zeros(2), 50)
    told = identified_diffdrive_disturbance(plant, plant.physics)
    print(
        f"physics steps {steps} ({cut_steps} with a motor cut, left out), "
        f"{h * 1e3:.2f} ms each, inputs held over {dt * 1e3:.0f} ms periods"
    )
    print(
        f"largest ‖p̈ − u‖ {worst:.4f} m/s² ({worst_at}); 99th percentile "
        f"{np.percentile(errors, 99):.4f}, median {np.median(errors):.4f}"
    )
    print(f"bound the certificate is told     {told:.4f} m/s² (covers it: {worst <= told})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mass-error", type=float, default=0.0, help="true mass = (1+e)·believed")
    parser.add_argument("--robot", choices=("omni", "diffdrive"), default="omni")
    args = parser.parse_args()
    if args.robot == "diffdrive":
        diffdrive_sysid()
        return
    scenario = load_builtin("fig4")
    data = scenario.model_dump(mode="json", exclude={"base_dir", "source"}, exclude_none=True)
    data["physics"] = "mujoco"
    data["world"] = {"circles": [{"center": [500.0, 500.0], "radius": 0.5}]}
    if args.mass_error:
        data["robot"]["mismatch"] = {"mass": args.mass_error}
        data["robot"]["input_gain"] = [1 / (1 + args.mass_error) * 0.99, 1.01]
        data["safety"] = {"method": "moving-governor"}
    from safetrack.config import parse_scenario

    loop, x0 = build(parse_scenario(data, "sysid"))
    plant = loop.plant
    step = plant.period_integrator(loop.design, 0.0, loop.config.dt, loop.config.substeps)
    dt, h = loop.config.dt, loop.config.dt / loop.config.substeps
    accel, speed = plant.acceleration_limit, plant.speed_limit
    x = x0.copy()
    commands, measured = [], []
    for _, a, periods in manoeuvres(accel, speed, dt):
        for _ in range(periods):
            u = np.array([a[0], a[1], 0.0])
            v = np.hypot(x[1], x[3])
            if v >= speed and float(a @ x[[1, 3]]) > 0:
                u[:2] = 0.0  # stay within the robot's top speed, as every layer does
            x_next, _, _ = step(x, loop.design.system.C @ x, loop.design.system.C @ x, u)
            commands.append(u[:2])
            measured.append((x_next[[1, 3]] - x[[1, 3]]) / dt)
            x = x_next
    U, A = np.array(commands), np.array(measured)
    moving = np.hypot(*U.T) > 0
    gain = float(np.sum(U[moving] * A[moving]) / np.sum(U[moving] * U[moving]))
    residual = A - gain * U
    w_fit = float(np.max(np.hypot(*residual.T)))
    w_unit = float(np.max(np.hypot(*(A - U).T)))
    told = identified_disturbance(plant.plant, MujocoParams())
    believed = plant.plant.model_params or plant.plant.params
    print(f"periods {len(U)}, physics step {h * 1e3:.2f} ms, control period {dt * 1e3:.0f} ms")
    print(
        f"input gain fitted        {gain:.4f} (believed / true mass: "
        f"{believed.mass / plant.plant.params.mass:.4f})"
    )
    print(f"largest disturbance, fitted gain  {w_fit:.4f} m/s²")
    print(f"largest disturbance, gain 1       {w_unit:.4f} m/s²")
    # With an input-gain range the tube takes the gain's part; the push is what remains.
    rest = w_fit if args.mass_error else w_unit
    print(f"bound the certificate is told     {told:.4f} m/s² (covers the rest: {rest <= told})")


if __name__ == "__main__":
    main()
