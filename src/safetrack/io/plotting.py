"""Figures like the paper's Fig. 3 and Fig. 4 (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import PatchCollection
from matplotlib.patches import Circle, Polygon

from safetrack.planner.reference import FixedReference
from safetrack.simulator import recorded_scan
from safetrack.world import Obstacles, RasterWorld
from safetrack.world.movers import MovingWorld
from safetrack.world.three_d import World3D


def draw_world(ax: Axes, world: Obstacles, color: str = "0.55") -> None:
    """True obstacles: circles and polygons, or the occupied cells of a raster (a moving
    world's static part: :func:`draw_movers` draws the movers; a physics engine's world: the
    world it was built from)."""
    source = getattr(world, "source", None)
    if source is not None:
        world = source
    if isinstance(world, MovingWorld):
        if world.static is not None:
            draw_world(ax, world.static, color)
        return
    if isinstance(world, RasterWorld):
        x0, y0, x1, y1 = world.bounds
        ax.imshow(
            np.where(world.occupied.T, 0.55, 1.0),
            origin="lower",
            cmap="gray",
            vmin=0,
            vmax=1,
            extent=(x0, x1, y0, y1),
            interpolation="nearest",
            zorder=0,
        )
        return
    # One collection per kind: hundreds of separate patches make animations crawl.
    shapes = [Circle(c, r) for c, r in zip(world.circle_centers, world.circle_radii, strict=True)]
    shapes += [Polygon(np.asarray(p.exterior.coords), closed=True) for p in world.polygons]
    holes = [
        Polygon(np.asarray(h.coords), closed=True) for p in world.polygons for h in p.interiors
    ]
    if shapes:
        ax.add_collection(PatchCollection(shapes, facecolor=color, edgecolor="none", zorder=1))
    if holes:
        ax.add_collection(PatchCollection(holes, facecolor="white", edgecolor="none", zorder=1))


def draw_movers(
    ax: Axes, positions: np.ndarray, radii: np.ndarray, k: int, trails: bool = False
) -> list[Circle]:
    """The movers at sample k (``positions`` (samples, movers, 2), trajectory.npz's
    ``obstacle_positions``), and with ``trails`` the way each came; returns the discs."""
    if positions.shape[0] == 0:
        return []
    discs = []
    for j, r in enumerate(radii):
        if trails:
            ax.plot(
                positions[: k + 1, j, 0],
                positions[: k + 1, j, 1],
                color="tab:red",
                lw=0.6,
                alpha=0.35,
                zorder=1,
            )
        disc = Circle(
            positions[k, j],
            r,
            facecolor="tab:red",
            edgecolor="none",
            alpha=0.55,
            zorder=2,
            label="mover" if j == 0 else None,
        )
        ax.add_patch(disc)
        discs.append(disc)
    return discs


def snapshot_index(t: np.ndarray, snapshot_time: float | None) -> int:
    """The sample nearest the requested time (the middle of the run by default)."""
    if len(t) == 0:
        return 0
    if snapshot_time is None:
        return len(t) // 2
    return int(np.argmin(np.abs(t - snapshot_time)))


def run_region(
    world: Obstacles, *point_sets: np.ndarray, margin: float = 0.15
) -> tuple[float, float, float, float]:
    """The part of the world a run used: the box around its points (robot, governor, paths,
    goal) widened by ``margin`` of its size (at least 1 m), inside the world's bounds — so a run
    in a corner of a large map is not drawn as a speck."""
    pts = [np.asarray(p, dtype=float)[:, :2] for p in point_sets if p is not None and len(p)]
    pts = [p[np.all(np.isfinite(p), axis=1)] for p in pts]
    pts = [p for p in pts if len(p)]
    wx0, wy0, wx1, wy1 = world.bounds
    if not pts:
        return world.bounds
    allp = np.vstack(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = np.maximum(margin * (hi - lo).max(), 1.0)
    return (
        max(lo[0] - pad, wx0),
        max(lo[1] - pad, wy0),
        min(hi[0] + pad, wx1),
        min(hi[1] + pad, wy1),
    )


def _frame(
    ax: Axes, world: Obstacles, title: str, region: tuple[float, float, float, float] | None = None
) -> None:
    xmin, ymin, xmax, ymax = region or world.bounds
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _radius(value: float) -> float:
    """A ball radius from the record: NaN (a layer without these terms) draws nothing."""
    return max(float(value), 0.0) if np.isfinite(value) else 0.0


def draw_snapshot(
    ax: Axes,
    tr: dict[str, np.ndarray],
    k: int,
    path: np.ndarray | None = None,
    hits: np.ndarray | None = None,
) -> None:
    """Robot, governor, ḡ, the obstacle-distance ball and the local safe zone at sample k."""
    y, g, gb = tr["y"][k, :2], tr["g"][k, :2], tr["g_bar"][k, :2]
    d, rho = _radius(tr["distance"][k]), _radius(tr["radius"][k])
    ax.add_patch(Circle(g, d, color="0.6", alpha=0.35, zorder=2, label="d_s(g, O) ball"))
    ax.add_patch(Circle(g, rho, color="gold", alpha=0.6, zorder=3, label="local safe zone"))
    if path is not None:
        ax.plot(path[:, 0], path[:, 1], "-", color="tab:blue", lw=1.2, zorder=4, label="path r")
    if hits is not None and len(hits):
        ax.plot(hits[:, 0], hits[:, 1], ".", color="red", ms=2, zorder=4, label="lidar hits")
    ax.plot(*y, "o", color="green", ms=6, zorder=5, label="output y")
    ax.plot(*g, "o", color="blue", ms=5, zorder=5, label="governor g")
    ax.plot(*gb, "o", color="purple", ms=5, zorder=5, label="local goal ḡ")


def draw_energy(ax: Axes, tr: dict[str, np.ndarray], lipschitz: float) -> None:
    """ΔE = d_s² - L²V with its two components against time (Fig. 3, bottom)."""
    t = tr["t"]
    ax.plot(t, tr["delta_e"], color="tab:blue", label="ΔE = b(x, g)")
    ax.plot(t, np.sign(tr["distance"]) * tr["distance"] ** 2, color="tab:green", label="d_s²(g, O)")
    ax.plot(t, lipschitz**2 * tr["lyapunov"], color="tab:orange", label="L²·V(x, g)")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_yscale("symlog", linthresh=1.0)
    # Plain numbers (0.1, 10, 100) rather than the symlog default's 3.3559×10⁻¹.
    ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.legend(loc="best", fontsize=8)
    ax.set_title("PBF and its safety and stability components", fontsize=10)


def draw_stopping_certificate(ax: Axes, tr: dict[str, np.ndarray]) -> None:
    """The moving governor's terms against time: the chain slack σ (its invariant), the
    certified clearance d̂ at g, the robot's error bound r = c_p√V, and the governor's speed."""
    t = tr["t"]
    ax.plot(t, tr["delta_e"], color="tab:blue", label="chain slack σ [m] (invariant ≥ 0)")
    ax.plot(t, tr["distance"], color="tab:green", lw=0.8, label="certified clearance d̂(g) [m]")
    ax.plot(t, tr["radius"], color="tab:orange", label="error bound r = c_p√V [m]")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("m")
    speed_ax = ax.twinx()
    speed_ax.plot(t, tr["layer_speed"], color="tab:purple", lw=0.8, label="governor speed")
    speed_ax.set_ylabel("governor speed [m/s]")
    handles = ax.get_legend_handles_labels()
    more = speed_ax.get_legend_handles_labels()
    ax.legend(handles[0] + more[0], handles[1] + more[1], loc="upper right", fontsize=8)
    ax.set_title("moving governor: stopping certificate and speed", fontsize=10)


def _certificate_and_save(
    fig: Any, ax: Axes, tr: dict[str, np.ndarray], lipschitz: float, out: Path
) -> None:
    """The bottom panel (the moving governor's stopping certificate, else ΔE of the paper's
    governor), then the figure written to ``out`` and closed."""
    if "layer_speed" in tr:
        draw_stopping_certificate(ax, tr)
    else:
        draw_energy(ax, tr, lipschitz)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def figure_run(
    out: Path,
    tr: dict[str, np.ndarray],
    world: Obstacles,
    path: np.ndarray,
    lipschitz: float,
    snapshot_time: float | None = None,
    title: str = "",
    hits: np.ndarray | None = None,
    grid: dict[str, Any] | None = None,
    snapshot_path: np.ndarray | None = None,
    movers: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Fig. 3 / Fig. 4 style figure: paths, a snapshot, (the occupancy grid), ΔE against time;
    ``movers`` (positions per sample, radii): moving obstacles, with their trails on the paths
    panel and where they are in the snapshot."""
    k = snapshot_index(tr["t"], snapshot_time)
    ncols = 3 if grid is not None else 2
    fig = plt.figure(figsize=(6 * ncols, 9))
    gs = fig.add_gridspec(2, ncols, height_ratios=[1.3, 1])
    ax0 = fig.add_subplot(gs[0, 0])
    draw_world(ax0, world)
    ax0.plot(path[:, 0], path[:, 1], "--", color="tab:blue", lw=1, label="reference path")
    ax0.plot(tr["y"][:, 0], tr["y"][:, 1], color="green", lw=1.5, label="system output y")
    ax0.plot(tr["g"][:, 0], tr["g"][:, 1], color="blue", lw=1, alpha=0.7, label="governor g")
    ax0.plot(*path[-1, :2], "*", color="green", ms=12, label="goal")
    if movers is not None:
        draw_movers(ax0, movers[0], movers[1], len(tr["t"]) - 1, trails=True)
    seen = None if movers is None or not movers[0].size else movers[0].reshape(-1, 2)
    region = run_region(world, tr["y"], tr["g"], path, snapshot_path, seen)
    _frame(ax0, world, title or "paths", region)
    # "best": matplotlib places the legend where it covers the fewest drawn points.
    ax0.legend(loc="best", fontsize=7)
    ax1 = fig.add_subplot(gs[0, 1])
    draw_world(ax1, world)
    draw_snapshot(ax1, tr, k, snapshot_path if snapshot_path is not None else path, hits)
    if movers is not None:
        draw_movers(ax1, movers[0], movers[1], k)
    _frame(
        ax1,
        world,
        f"snapshot at t = {tr['t'][k]:.1f} s" if len(tr["t"]) else "snapshot",
        region,
    )
    ax1.legend(loc="best", fontsize=7)
    if grid is not None:
        ax2 = fig.add_subplot(gs[0, 2])
        occ = (grid["state"] == 1).astype(float) + 0.45 * grid["inflated"].astype(float)
        ax2.imshow(
            np.minimum(occ, 1.0).T,
            origin="lower",
            cmap="Greys",
            extent=grid["extent"],
            vmin=0,
            vmax=1,
            interpolation="nearest",
        )
        ax2.plot(tr["y"][:, 0], tr["y"][:, 1], color="green", lw=1)
        ax2.plot(path[:, 0], path[:, 1], "-", color="tab:blue", lw=1)
        _frame(ax2, world, f"occupancy grid ({grid['resolution']} m/cell; gray: inflated)", region)
    _certificate_and_save(fig, fig.add_subplot(gs[1, :]), tr, lipschitz, out)


def plan_at(arrays: dict[str, np.ndarray], t: float) -> np.ndarray | None:
    """The reference path in force at time t, from a run's plan history (None if none)."""
    times = arrays.get("plan_times")
    if times is None or len(times) == 0:
        return None
    i = int(np.searchsorted(times, t, side="right")) - 1
    if i < 0:
        return None
    starts = arrays["plan_starts"]
    end = starts[i + 1] if i + 1 < len(starts) else len(arrays["plan_points"])
    return arrays["plan_points"][starts[i] : end]


def draw_world_3d(ax: Any, world: World3D, color: str = "0.55") -> None:
    """Cylinders as surfaces, boxes as their edges, spheres and meshes as surfaces."""
    theta = np.linspace(0, 2 * np.pi, 24)
    for (cx, cy), r, (z0, z1) in zip(
        world.cylinder_axes, world.cylinder_radii, world.cylinder_z, strict=True
    ):
        xs = cx + r * np.cos(theta)
        ys = cy + r * np.sin(theta)
        ax.plot_surface(
            np.vstack([xs, xs]),
            np.vstack([ys, ys]),
            np.array([[z0] * 24, [z1] * 24]),
            color=color,
            alpha=0.55,
            linewidth=0,
        )
    corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    edges = [
        (a, b) for a in range(8) for b in range(a + 1, 8) if np.sum(corners[a] != corners[b]) == 1
    ]
    for c, h, rot in zip(
        world.box_centers, world.box_half_extents, world.box_rotations, strict=True
    ):
        pts = c + (corners * h) @ rot.T
        for a, b in edges:
            ax.plot(*pts[[a, b]].T, color="0.35", lw=0.8)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(0, np.pi, 9))
    for c, r in zip(world.sphere_centers, world.sphere_radii, strict=True):
        ax.plot_surface(
            c[0] + r * np.cos(u) * np.sin(v),
            c[1] + r * np.sin(u) * np.sin(v),
            c[2] + r * np.cos(v),
            color=color,
            alpha=0.55,
            linewidth=0,
        )
    if len(world.triangles):
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        ax.add_collection3d(Poly3DCollection(world.triangles, color=color, alpha=0.4))


def figure_run_3d(
    out: Path,
    tr: dict[str, np.ndarray],
    world: World3D,
    path: np.ndarray,
    lipschitz: float,
    snapshot_time: float | None = None,
    title: str = "",
) -> None:
    """The 3-D run figure: the obstacles, the paths of y and g, the reference path and the
    obstacle-distance ball d_s(g) at the snapshot (the moving governor's: the certified d̂(g));
    below, ΔE, d_s² and L²V against time, or the moving governor's stopping certificate."""
    k = snapshot_index(tr["t"], snapshot_time)
    fig = plt.figure(figsize=(14, 11))
    gs = fig.add_gridspec(2, 1, height_ratios=[1.6, 1])
    ax = fig.add_subplot(gs[0, 0], projection="3d")
    draw_world_3d(ax, world)
    ax.plot(*path[:, :3].T, "--", color="tab:blue", lw=1, label="reference path (final plan)")
    ax.plot(*tr["y"][:, :3].T, color="green", lw=1.8, label="system output y")
    ax.plot(*tr["g"][:, :3].T, color="blue", lw=1, alpha=0.7, label="governor g")
    ax.plot(*path[-1, :3], "*", color="green", ms=12, label="goal")
    if len(tr["t"]):
        g, d = tr["g"][k, :3], float(tr["distance"][k])
        if d > 0:
            u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
            ax.plot_wireframe(
                g[0] + d * np.cos(u) * np.sin(v),
                g[1] + d * np.sin(u) * np.sin(v),
                g[2] + d * np.cos(v),
                color="tab:orange",
                lw=0.5,
                alpha=0.7,
                label=("d̂(g) ball" if "layer_speed" in tr else "d_s(g, O) ball")
                + f" at t = {tr['t'][k]:.1f} s",
            )
    lo, hi = np.array(world.bounds[:3]), np.array(world.bounds[3:])
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.view_init(elev=35, azim=-70)
    ax.set_title(title or "paths", fontsize=11)
    ax.legend(loc="upper left", fontsize=8)
    _certificate_and_save(fig, fig.add_subplot(gs[1, 0]), tr, lipschitz, out)


def figure_for_result(
    out: Path, loop: Any, result: Any, snapshot_time: float | None, title: str
) -> None:
    """The run figure: Fig. 3 style for a fixed path, Fig. 4 style (hits, grid) with a planner,
    and a 3-D figure for a 3-D world."""
    tr = result.trajectory
    if isinstance(loop.reference, FixedReference):
        path = loop.reference.path
    else:
        final = plan_at(result.arrays, float(tr["t"][-1]))
        path = final if final is not None else tr["g"]
    world = getattr(loop.world, "source", loop.world)  # a physics engine's: its source
    if isinstance(world, World3D):
        figure_run_3d(out, tr, world, path, loop.design.lipschitz, snapshot_time, title)
        return
    k = snapshot_index(tr["t"], snapshot_time)
    arrays = result.arrays
    grid = None
    hits = None
    snapshot_path = plan_at(arrays, float(tr["t"][k]))
    if "map_state" in arrays:
        state = arrays["map_state"]
        x0, y0 = arrays["map_origin"]
        res = float(arrays["map_resolution"])
        grid = {
            "state": state,
            "inflated": arrays["map_inflated"],
            "resolution": res,
            "extent": (x0, x0 + state.shape[0] * res, y0, y0 + state.shape[1] * res),
        }
    scan = recorded_scan(arrays, k)
    if scan is not None:
        hits = scan.hits
    figure_run(
        out,
        tr,
        loop.world,
        path,
        loop.design.lipschitz,
        snapshot_time,
        title=title,
        hits=hits,
        grid=grid,
        snapshot_path=snapshot_path,
        movers=_movers_of(arrays),
    )


def _movers_of(arrays: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray] | None:
    """The recorded movers (positions per sample, radii), or None in a static world."""
    if "obstacle_positions" not in arrays:
        return None
    return arrays["obstacle_positions"], arrays["obstacle_radii"]


def animate_run(
    out_stem: Path, loop: Any, result: Any, title: str = "", frames: int = 120, fps: int = 15
) -> list[Path]:
    """An animation of the run: GIF always (Pillow), MP4 too when ffmpeg is available.

    The world is drawn once; each frame only moves the robot, governor, ḡ, the two balls, the
    lidar hits and the current path."""
    from matplotlib import animation

    tr = result.trajectory
    n = len(tr["t"])
    if n == 0:
        return []
    picks = np.unique(np.linspace(0, n - 1, min(frames, n)).astype(int))
    fig, ax = plt.subplots(figsize=(7, 6))
    draw_world(ax, loop.world)
    _frame(ax, loop.world, title)
    ball = Circle((0, 0), 0, color="0.6", alpha=0.35, zorder=2)
    zone = Circle((0, 0), 0, color="gold", alpha=0.6, zorder=3)
    ax.add_patch(ball)
    ax.add_patch(zone)
    (trail,) = ax.plot([], [], color="green", lw=1, zorder=4)
    (path_line,) = ax.plot([], [], "-", color="tab:blue", lw=1.2, zorder=4)
    (hit_dots,) = ax.plot([], [], ".", color="red", ms=2, zorder=4)
    (robot,) = ax.plot([], [], "o", color="green", ms=6, zorder=5)
    (gov,) = ax.plot([], [], "o", color="blue", ms=5, zorder=5)
    (goal,) = ax.plot([], [], "o", color="purple", ms=5, zorder=5)
    movers = _movers_of(result.arrays)
    discs = [] if movers is None else draw_movers(ax, movers[0], movers[1], 0)
    fixed_path = loop.reference.path if isinstance(loop.reference, FixedReference) else None

    def draw(i: int) -> None:
        k = int(picks[i])
        y, g, gb = tr["y"][k, :2], tr["g"][k, :2], tr["g_bar"][k, :2]
        ball.set_center(g)
        ball.set_radius(_radius(tr["distance"][k]))
        zone.set_center(g)
        zone.set_radius(_radius(tr["radius"][k]))
        trail.set_data(tr["y"][: k + 1, 0], tr["y"][: k + 1, 1])
        path = plan_at(result.arrays, float(tr["t"][k]))
        path = fixed_path if path is None else path
        if path is not None:
            path_line.set_data(path[:, 0], path[:, 1])
        scan = recorded_scan(result.arrays, k)
        if scan is not None:
            hits = scan.hits
            hit_dots.set_data(hits[:, 0], hits[:, 1])
        for j, disc in enumerate(discs):
            disc.set_center(movers[0][k, j])
        robot.set_data([y[0]], [y[1]])
        gov.set_data([g[0]], [g[1]])
        goal.set_data([gb[0]], [gb[1]])
        ax.set_title(f"{title}  t = {tr['t'][k]:.1f} s  ΔE = {tr['delta_e'][k]:.3g}", fontsize=10)

    anim = animation.FuncAnimation(fig, draw, frames=len(picks))
    written = []
    gif = out_stem.with_suffix(".gif")
    anim.save(gif, writer=animation.PillowWriter(fps=fps), dpi=80)
    written.append(gif)
    if animation.FFMpegWriter.isAvailable():
        mp4 = out_stem.with_suffix(".mp4")
        anim.save(mp4, writer=animation.FFMpegWriter(fps=fps), dpi=100)
        written.append(mp4)
    plt.close(fig)
    return written
