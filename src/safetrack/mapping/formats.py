"""Map files usable in scenarios: ROS map_server (YAML + PGM/PNG), MovingAI ``.map`` grids,
BARN Gazebo worlds (``.world`` SDF of cylinders), DynaBARN worlds (walls and movers whose
keyframes are in ``trajectories.json`` beside them), and shapes in YAML."""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Literal

import numpy as np

from safetrack.errors import InvalidParameterError, MapFormatError
from safetrack.io.safe_yaml import load_yaml, read_text
from safetrack.world import RasterWorld, World
from safetrack.world.movers import KeyframeTrajectory, Mover, MovingWorld

#: BARN Gazebo worlds: the default cylinder radius and the region the worlds occupy.
BARN_CYLINDER_RADIUS = 0.075
BARN_BOUNDS = (-5.0, 0.0, 0.5, 14.5)


def _read_text(path: Path) -> str:
    return read_text(path, MapFormatError, "map file")


def _read_yaml(path: Path) -> object:
    return load_yaml(_read_text(path), str(path), MapFormatError)


def load_ros_map(
    path: str | Path, unknown_is_free: bool = False, boundary_wall: bool = True
) -> RasterWorld:
    """A ROS map_server map: YAML with image, resolution, origin, negate, occupied_thresh,
    free_thresh, mode, as map_server reads it: a pixel's occupancy probability is
    p = (255 - v)/255 (v/255 with negate); it is occupied when p > occupied_thresh, free when
    p < free_thresh, unknown between. Unknown is an obstacle of the true world unless
    ``unknown_is_free``. ``mode`` trinary and scale give the same true world (scale only grades
    the unknown band for costmaps); raw and a non-zero origin yaw are refused. With
    ``boundary_wall`` the outside of the image is a wall (see :func:`walled`).

    Axes: image row 0 is the top; cell (ix, iy) = (column, H - 1 - row) spans
    [x0 + ix·res, x0 + (ix + 1)·res) × [y0 + iy·res, …) from the origin (x0, y0)."""
    p = Path(path)
    meta = _read_yaml(p)
    if not isinstance(meta, dict):
        raise MapFormatError(str(p), "must be a mapping", None, "")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise MapFormatError(f"{p.name}: {key}", "is required in a ROS map YAML", None, "")
    try:
        resolution = float(meta["resolution"])
        origin = [float(v) for v in meta["origin"]]
        negate = int(meta.get("negate", 0))
        occupied_thresh = float(meta.get("occupied_thresh", 0.65))
        free_thresh = float(meta.get("free_thresh", 0.196))
    except (TypeError, ValueError) as exc:
        raise MapFormatError(str(p), f"bad value ({exc})", None, "") from None
    if not (np.isfinite(resolution) and resolution > 0):
        raise MapFormatError(f"{p.name}: resolution", "must be a finite number > 0", resolution, "")
    if len(origin) < 2 or not all(np.isfinite(origin)):
        raise MapFormatError(f"{p.name}: origin", "must be [x, y, yaw], finite", origin, "")
    if len(origin) > 2 and abs(origin[2]) > 1e-12:
        raise MapFormatError(
            f"{p.name}: origin",
            "a rotated map (yaw ≠ 0) is not supported",
            origin[2],
            "rotate the image so that its rows run along x, and set yaw to 0",
        )
    if not (0.0 <= free_thresh <= occupied_thresh <= 1.0):
        raise MapFormatError(
            f"{p.name}: free_thresh",
            "needs 0 <= free_thresh <= occupied_thresh <= 1",
            (free_thresh, occupied_thresh),
            "e.g. free_thresh 0.196, occupied_thresh 0.65",
        )
    mode = str(meta.get("mode", "trinary"))
    if mode not in ("trinary", "scale"):
        raise MapFormatError(
            f"{p.name}: mode",
            f"'{mode}' is not supported (only trinary and scale)",
            mode,
            "convert the map to trinary",
        )
    image_path = (p.parent / str(meta["image"])).resolve()
    pixels = _read_image(image_path)
    prob = pixels / 255.0 if negate else (255.0 - pixels) / 255.0
    blocked_rows = prob > occupied_thresh
    if not unknown_is_free:
        blocked_rows |= prob >= free_thresh
    # Image row 0 is the top (largest y); the raster is indexed [ix, iy] from the origin.
    occupied = np.ascontiguousarray(blocked_rows[::-1].T)
    world = RasterWorld(occupied, (origin[0], origin[1]), resolution)
    return walled(world) if boundary_wall else world


def walled(world: RasterWorld) -> RasterWorld:
    """The raster with a wall one cell thick around it, outside its cells: a map's outside is
    not open space (MovingAI's benchmark treats it as blocked; a ROS map's is unknown)."""
    occ = np.pad(world.occupied, 1, constant_values=True)
    x0, y0 = world.origin
    res = world.resolution
    return RasterWorld(occ, (x0 - res, y0 - res), res)


def _read_image(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            return np.asarray(img.convert("L"), dtype=float)
    except FileNotFoundError:
        raise MapFormatError(str(path), "map image not found", None, "check 'image:'") from None
    except Image.DecompressionBombError as exc:
        raise MapFormatError(
            str(path),
            f"map image is too large to read safely ({exc})",
            None,
            "crop or downsample it",
        ) from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise MapFormatError(
            str(path), f"map image is corrupt or unreadable ({exc})", None, ""
        ) from None


MOVINGAI_BLOCKED = set("@OTW")
MOVINGAI_FREE = set(".GS")


def load_movingai_map(
    path: str | Path,
    resolution: float = 1.0,
    origin: tuple[float, float] = (0.0, 0.0),
    boundary_wall: bool = True,
) -> RasterWorld:
    """A MovingAI benchmark ``.map`` grid ('@', 'O', 'T', 'W' blocked; '.', 'G', 'S' free).

    Axes: row 0 is the top; the cell of row r, column c is (ix, iy) = (c, H - 1 - r), with
    centre x = (c + 0.5)·resolution, y = (H - r - 0.5)·resolution from ``origin``. With
    ``boundary_wall`` the outside of the grid is a wall, as in the benchmark."""
    p = Path(path)
    lines = _read_text(p).splitlines()
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            header[parts[0]] = parts[1]
        i += 1
    try:
        height, width = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise MapFormatError(
            str(p), "MovingAI header needs 'height N' and 'width N' before 'map'", None, ""
        ) from None
    rows = lines[i + 1 : i + 1 + height]
    if len(rows) != height or any(len(r) < width for r in rows):
        raise MapFormatError(str(p), f"expected {height} rows of {width} cells", None, "")
    chars = np.array([list(r[:width]) for r in rows])
    unknown = set(np.unique(chars)) - MOVINGAI_BLOCKED - MOVINGAI_FREE
    if unknown:
        raise MapFormatError(str(p), f"unknown cell characters {sorted(unknown)}", None, "")
    blocked = np.isin(chars, list(MOVINGAI_BLOCKED))
    world = RasterWorld(np.ascontiguousarray(blocked[::-1].T), origin, resolution)
    return walled(world) if boundary_wall else world


def load_movingai_scenarios(
    path: str | Path, resolution: float = 1.0
) -> list[tuple[Path, tuple[float, float], tuple[float, float]]]:
    """The start/goal pairs of a MovingAI ``.scen`` file (``version 1``; per line: bucket, map,
    width, height, start x, start y, goal x, goal y, optimal length) as (map file, start, goal)
    in world coordinates: the centre of cell (column x, row y) is ((x + 0.5)·res,
    (H - y - 0.5)·res), as :func:`load_movingai_map` places it. Map files are found beside the
    ``.scen`` file."""
    p = Path(path)
    lines = [ln for ln in _read_text(p).splitlines() if ln.strip()]
    if not lines or not lines[0].lower().startswith("version"):
        raise MapFormatError(str(p), "a MovingAI .scen file starts with 'version 1'", None, "")
    out = []
    for number, line in enumerate(lines[1:], start=2):
        parts = line.split("\t") if "\t" in line else line.split()
        if len(parts) < 9:
            raise MapFormatError(
                f"{p.name}: line {number}",
                "needs 9 fields (bucket map w h sx sy gx gy length)",
                line,
                "",
            )
        try:
            height = int(parts[3])
            sx, sy, gx, gy = (int(v) for v in parts[4:8])
        except ValueError:
            raise MapFormatError(
                f"{p.name}: line {number}", "has a non-integer size or cell", line, ""
            ) from None
        start = ((sx + 0.5) * resolution, (height - sy - 0.5) * resolution)
        goal = ((gx + 0.5) * resolution, (height - gy - 0.5) * resolution)
        out.append((p.parent / Path(parts[1]).name, start, goal))
    if not out:
        raise MapFormatError(str(p), "holds no scenario lines", None, "")
    return out


def load_barn_world(path: str | Path) -> World:
    """Cylinders of a BARN Gazebo world: the first pose of each ``unit_cylinder`` model."""
    p = Path(path)
    try:
        root = ET.fromstring(_read_text(p))
    except ET.ParseError as exc:
        raise MapFormatError(str(p), f"corrupt SDF/XML ({exc})", None, "") from None
    centers: dict[str, tuple[float, float]] = {}
    radii: dict[str, float] = {}
    for model in root.iter("model"):
        name = model.get("name", "")
        if not name.startswith("unit_cylinder") or name in centers:
            continue
        pose = model.find("pose")
        if pose is None or not pose.text:
            continue
        try:
            x, y = (float(v) for v in pose.text.split()[:2])
        except ValueError:
            raise MapFormatError(str(p), f"bad pose for {name}", pose.text, "") from None
        centers[name] = (x, y)
        r = model.find(".//cylinder/radius")
        try:
            radius = float(r.text) if r is not None and r.text else BARN_CYLINDER_RADIUS
        except ValueError:
            raise MapFormatError(
                f"{p.name}: {name}", "cylinder radius is not a number", r.text, ""
            ) from None
        if not (np.isfinite(radius) and radius > 0):
            raise MapFormatError(f"{p.name}: {name}", "cylinder radius must be > 0", radius, "")
        radii[name] = radius
    if not centers:
        raise MapFormatError(str(p), "no unit_cylinder models found", None, "is this a BARN world?")
    names = sorted(centers, key=lambda n: (len(n), n))
    return World(
        np.array([centers[n] for n in names]),
        np.array([radii[n] for n in names]),
        bounds=BARN_BOUNDS,
    )


#: DynaBARN: the arena the walls enclose (the robot starts outside it, at x = 11).
DYNABARN_BOUNDS = (-11.0, -11.0, 13.0, 11.0)
_MODEL = re.compile(r"<model\s+name=['\"]([^'\"]+)['\"]\s*>(.*?)</model>", re.S)
_PLUGIN = re.compile(r"<plugin[^>]*filename=['\"]([^'\"]*libobs_[^'\"]*\.so)['\"]")
_POSE = re.compile(r"<pose[^>]*>([^<]*)</pose>")
_SIZE = re.compile(r"<box>\s*<size>([^<]*)</size>")
_RADIUS = re.compile(r"<cylinder>\s*<radius>([^<]*)</radius>")


def is_dynabarn_world(path: str | Path) -> bool:
    """Whether a Gazebo world has DynaBARN movers (models with a ``*libobs_*.so`` plugin)."""
    try:
        return _PLUGIN.search(_read_text(Path(path))) is not None
    except (OSError, UnicodeDecodeError):
        return False


def _numbers(text: str, where: str, count: int) -> list[float]:
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        raise MapFormatError(where, "is not a list of numbers", text.strip(), "") from None
    if len(values) < count or not all(math.isfinite(v) for v in values):
        raise MapFormatError(where, f"needs {count} finite numbers", text.strip(), "")
    return values


def load_dynabarn_world(
    path: str | Path,
    max_obstacle_speed: float | None = None,
    interpolation: Literal["spline", "linear"] = "linear",
) -> MovingWorld:
    """A DynaBARN world: its static boxes (the walls) and its movers (cylinders with a
    ``*libobs_*.so`` plugin), each on the looped keyframes of ``trajectories.json`` in the
    same folder. The files are not well-formed XML (``<pose frame=>``); they are read as Gazebo
    reads them, model by model. The movers start at their first keyframe at t = 0.

    ``interpolation``: "linear" (default) or "spline", Gazebo's own (docs/moving_obstacles.md
    says why the default is not Gazebo's)."""
    p = Path(path)
    text = _read_text(p)
    table = p.parent / "trajectories.json"
    if not table.exists():
        raise MapFormatError(
            str(table),
            "is missing: a DynaBARN world's movers need their keyframes",
            None,
            "put trajectories.json (plugin file → duration and waypoints) beside the world",
        )
    try:
        trajectories = json.loads(table.read_text(encoding="utf-8"))["trajectories"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise MapFormatError(
            str(table), f"is not a trajectories table ({exc})", None, '{"trajectories": {…}}'
        ) from None
    boxes: list[list[tuple[float, float]]] = []
    movers: list[Mover] = []
    for name, body in _MODEL.findall(text):
        where = f"{p.name}: {name}"
        plugin = _PLUGIN.search(body)
        if plugin is None:
            size, pose = _SIZE.search(body), _POSE.search(body)
            if size is None or pose is None:
                continue  # not a box (ground plane, sun)
            sx, sy = _numbers(size.group(1), f"{where} <size>", 3)[:2]
            x, y, _, _, _, yaw = _numbers(pose.group(1), f"{where} <pose>", 6)[:6]
            c, s = math.cos(yaw), math.sin(yaw)
            corners = [(-sx / 2, -sy / 2), (sx / 2, -sy / 2), (sx / 2, sy / 2), (-sx / 2, sy / 2)]
            boxes.append([(x + c * u - s * v, y + s * u + c * v) for u, v in corners])
            continue
        entry = trajectories.get(plugin.group(1))
        if not isinstance(entry, dict) or "waypoints" not in entry or "duration" not in entry:
            raise MapFormatError(
                where,
                f"its plugin {plugin.group(1)} has no entry in {table.name}",
                None,
                "add its duration and waypoints [[t, x, y], …] to trajectories.json",
            )
        radius = _RADIUS.search(body)
        r = _numbers(radius.group(1), f"{where} <radius>", 1)[0] if radius else 0.5
        try:
            keys = np.asarray(entry["waypoints"], dtype=float)
            if keys.ndim != 2 or keys.shape[1] != 3:
                raise ValueError(f"shape {keys.shape}")
            trajectory = KeyframeTrajectory(
                keys[:, 0],
                keys[:, 1:],
                float(entry["duration"]),
                loop=True,
                interpolation=interpolation,
                name=where,
            )
            movers.append(Mover(r, trajectory, name))
        except (TypeError, ValueError) as exc:
            raise MapFormatError(
                where, f"has unreadable waypoints ({exc})", None, "give [[t, x, y], …]"
            ) from None
        except InvalidParameterError as exc:
            raise MapFormatError(exc.field, exc.problem, exc.value, exc.fix) from None
    if not movers:
        raise MapFormatError(str(p), "has no movers (libobs plugins)", None, "")
    static = World.from_shapes(polygons=boxes, bounds=DYNABARN_BOUNDS)
    return MovingWorld(static, tuple(movers), max_obstacle_speed, DYNABARN_BOUNDS, p.name)


def _shapes_world(path: Path, meta: dict) -> World:
    """A shapes YAML (circles: [{center, radius}], polygons: [[[x, y], …]], bounds), checked
    entry by entry."""
    circles = []
    raw_circles = meta.get("circles") or []
    if not isinstance(raw_circles, list):
        raise MapFormatError(f"{path.name}: circles", "must be a list", raw_circles, "")
    for i, c in enumerate(raw_circles):
        if not (isinstance(c, dict) and "center" in c and "radius" in c):
            raise MapFormatError(
                f"{path.name}: circles.{i}",
                "must be a mapping with center and radius",
                c,
                "e.g. {center: [1, 2], radius: 0.5}",
            )
        circles.append((c["center"], c["radius"]))
    polygons = meta.get("polygons") or []
    if not isinstance(polygons, list):
        raise MapFormatError(f"{path.name}: polygons", "must be a list", polygons, "")
    try:
        bounds = tuple(float(v) for v in meta["bounds"]) if "bounds" in meta else None
        return World.from_shapes(circles=circles, polygons=polygons, bounds=bounds)
    except InvalidParameterError as exc:
        raise MapFormatError(f"{path.name}: {exc.field}", exc.problem, exc.value, exc.fix) from None
    except (TypeError, ValueError) as exc:
        raise MapFormatError(str(path), f"bad shape ({exc})", None, "") from None


def load_world_file(
    path: str | Path,
    resolution: float | None = None,
    unknown_is_free: bool = False,
    boundary_wall: bool = True,
) -> World | RasterWorld | MovingWorld:
    """Any supported map file, by its ending (the options: see the raster loaders)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".world":
        return load_dynabarn_world(p) if is_dynabarn_world(p) else load_barn_world(p)
    if suffix == ".map":
        return load_movingai_map(p, resolution or 1.0, boundary_wall=boundary_wall)
    if suffix in (".yaml", ".yml"):
        meta = _read_yaml(p)
        if isinstance(meta, dict) and "image" in meta:
            return load_ros_map(p, unknown_is_free, boundary_wall)
        if isinstance(meta, dict) and ("circles" in meta or "polygons" in meta):
            return _shapes_world(p, meta)
        raise MapFormatError(
            str(p),
            "YAML is neither a ROS map (image: …) nor shapes (circles: / polygons:)",
            None,
            "",
        )
    raise MapFormatError(
        str(p),
        f"unknown map format '{suffix}'",
        None,
        "use .yaml (ROS or shapes), .map (MovingAI) or .world (BARN)",
    )
