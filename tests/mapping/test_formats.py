import numpy as np
import pytest
from PIL import Image

from safetrack.errors import MapFormatError
from safetrack.mapping.formats import (
    load_movingai_map,
    load_ros_map,
    load_world_file,
)
from safetrack.world import RasterWorld


def _ros_map(tmp_path, negate=0, suffix="pgm"):
    pixels = np.full((4, 6), 254, dtype=np.uint8)  # free
    pixels[0, 5] = 0  # occupied, top-right pixel
    pixels[3, 0] = 0  # occupied, bottom-left pixel
    pixels[1, 1] = 205  # unknown (p = 0.196 < 0.65)
    if negate:
        pixels = 255 - pixels
    Image.fromarray(pixels).save(tmp_path / f"m.{suffix}")
    (tmp_path / "m.yaml").write_text(
        f"image: m.{suffix}\nresolution: 0.5\norigin: [-1.0, 2.0, 0.0]\nnegate: {negate}\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    return tmp_path / "m.yaml"


@pytest.mark.parametrize(("negate", "suffix"), [(0, "pgm"), (1, "png")])
def test_ros_map(tmp_path, negate, suffix):
    w = load_ros_map(_ros_map(tmp_path, negate, suffix), unknown_is_free=True, boundary_wall=False)
    assert isinstance(w, RasterWorld)
    assert w.occupied.shape == (6, 4)
    assert w.occupied.sum() == 2
    assert w.occupied[0, 0] and w.occupied[5, 3]  # bottom-left and top-right
    assert w.bounds == (-1.0, 2.0, 2.0, 4.0)
    # Exact distance to the bottom-left occupied square [-1, -0.5] × [2, 2.5].
    assert w.signed_distance(np.array([0.0, 2.25])) == pytest.approx(0.5)
    assert w.signed_distance(np.array([-0.75, 2.25])) < 0


def test_movingai_map(tmp_path):
    p = tmp_path / "a.map"
    p.write_text("type octile\nheight 3\nwidth 4\nmap\n@...\n.T..\n...@\n")
    w = load_movingai_map(p, resolution=2.0, boundary_wall=False)
    assert w.occupied.shape == (4, 3)
    assert w.occupied[0, 2] and w.occupied[1, 1] and w.occupied[3, 0]
    assert w.occupied.sum() == 3
    assert w.signed_distance(np.array([5.0, 1.0])) == pytest.approx(1.0)


def test_shapes_yaml(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("circles: [{center: [1, 2], radius: 0.5}]\npolygons: [[[3, 3], [4, 3], [4, 4]]]\n")
    w = load_world_file(p)
    assert len(w.circle_radii) == 1 and len(w.polygons) == 1


def test_map_file_errors(tmp_path):
    with pytest.raises(MapFormatError, match="map file not found"):
        load_world_file(tmp_path / "missing.world")
    bad = tmp_path / "bad.world"
    bad.write_text("<sdf><world><model name='unit_cylinder_1'>")
    with pytest.raises(MapFormatError, match="corrupt SDF/XML"):
        load_world_file(bad)
    (tmp_path / "m.yaml").write_text("image: nope.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(MapFormatError, match="map image not found"):
        load_world_file(tmp_path / "m.yaml")
    (tmp_path / "nope.pgm").write_bytes(b"P5 garbage")
    with pytest.raises(MapFormatError, match="corrupt or unreadable"):
        load_world_file(tmp_path / "m.yaml")
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(MapFormatError, match="unknown map format"):
        load_world_file(tmp_path / "x.txt")
    (tmp_path / "a.map").write_text("type octile\nheight 2\nwidth 2\nmap\n..\n")
    with pytest.raises(MapFormatError, match="expected 2 rows of 2 cells"):
        load_world_file(tmp_path / "a.map")


def test_ros_map_unknown_pixels_are_obstacles_unless_told(tmp_path):
    """map_server's trinary reading: occupied above occupied_thresh, free below free_thresh,
    unknown between — and unknown is an obstacle of the true world by default."""
    path = _ros_map(tmp_path)
    strict = load_ros_map(path, boundary_wall=False)
    assert strict.occupied.sum() == 3
    assert strict.occupied[1, 2]  # the grey pixel: row 1, column 1 -> (ix, iy) = (1, 2)
    lenient = load_ros_map(path, unknown_is_free=True, boundary_wall=False)
    assert lenient.occupied.sum() == 2 and not lenient.occupied[1, 2]


def test_raster_maps_are_walled_by_default(tmp_path):
    """The outside of a map is a wall one cell thick (MovingAI's rule), so a robot cannot
    cut a corner outside the grid."""
    p = tmp_path / "a.map"
    p.write_text("type octile\nheight 3\nwidth 4\nmap\n....\n....\n....\n")
    w = load_movingai_map(p, resolution=1.0)
    assert w.bounds == (-1.0, -1.0, 5.0, 4.0)
    assert w.occupied.sum() == 6 * 5 - 4 * 3  # the ring only
    # Inside the grid, 0.5 m from its left edge: the wall is 0.5 m away, not open space.
    assert w.signed_distance(np.array([0.5, 1.5])) == pytest.approx(0.5)
    assert w.signed_distance(np.array([-0.5, 1.5])) < 0
    ros = load_ros_map(_ros_map(tmp_path), unknown_is_free=True)
    assert ros.occupied.shape == (8, 6) and ros.bounds == (-1.5, 1.5, 2.5, 4.5)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ("mode: raw\n", "mode: 'raw' is not supported"),
        ("mode: scale\norigin: [0.0, 0.0, 0.5]\n", "origin: a rotated map (yaw ≠ 0)"),
        ("free_thresh: 0.9\n", "free_thresh: needs 0 <= free_thresh <= occupied_thresh <= 1"),
    ],
)
def test_ros_map_options_are_honoured_or_refused(tmp_path, extra, message):
    Image.fromarray(np.full((4, 6), 254, dtype=np.uint8)).save(tmp_path / "m.pgm")
    text = "image: m.pgm\nresolution: 0.5\n" + extra
    if "origin" not in extra:
        text += "origin: [0.0, 0.0, 0.0]\n"
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(MapFormatError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_ros_map(tmp_path / "m.yaml")


def test_ros_map_scale_mode_reads_like_trinary(tmp_path):
    path = _ros_map(tmp_path)
    text = path.read_text() + "mode: scale\n"
    path.write_text(text)
    assert load_ros_map(path, boundary_wall=False).occupied.sum() == 3


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("p.yaml", "polygons: [[[0, 0], [1, 1]]]\n", "polygons.0: needs at least 3 vertices"),
        ("c.yaml", "circles: [{center: [1, 2]}]\n", "circles.0: must be a mapping with center"),
        ("s.yaml", "circles: [3]\n", "circles.0: must be a mapping with center and radius"),
        ("r.yaml", "circles: [{center: [1, 2], radius: -1}]\n", "circles.0: needs a finite"),
        (
            "b.world",
            "<sdf><world><model name='unit_cylinder_0'><pose>1 2 0 0 0 0</pose><link>"
            "<collision><geometry><cylinder><radius>abc</radius></cylinder></geometry>"
            "</collision></link></model></world></sdf>",
            "unit_cylinder_0: cylinder radius is not a number",
        ),
    ],
)
def test_malformed_world_files_are_refused(tmp_path, name, content, message):
    (tmp_path / name).write_text(content)
    with pytest.raises(MapFormatError, match=message):
        load_world_file(tmp_path / name)


def test_an_image_claiming_billions_of_pixels_is_refused(tmp_path):
    (tmp_path / "big.pgm").write_bytes(b"P5\n100000 100000\n255\n" + b"\0" * 64)
    (tmp_path / "m.yaml").write_text("image: big.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(MapFormatError, match="map image is too large to read safely"):
        load_world_file(tmp_path / "m.yaml")


def test_movingai_scen_pairs_in_world_coordinates(tmp_path):
    (tmp_path / "a.map").write_text("type octile\nheight 3\nwidth 4\nmap\n....\n....\n....\n")
    (tmp_path / "a.scen").write_text("version 1\n0\tmaps/a.map\t4\t3\t0\t0\t3\t2\t3.82842712\n")
    from safetrack.mapping.formats import load_movingai_scenarios

    [(map_file, start, goal)] = load_movingai_scenarios(tmp_path / "a.scen", resolution=2.0)
    assert map_file == tmp_path / "a.map"  # found beside the .scen
    # Cell (column 0, row 0) is the top-left: centre (1, 5) at 2 m/cell; (3, 2) bottom-right.
    assert start == (1.0, 5.0) and goal == (7.0, 1.0)
    (tmp_path / "b.scen").write_text("version 1\n0\ta.map\t4\t3\t0\n")
    with pytest.raises(MapFormatError, match="needs 9 fields"):
        load_movingai_scenarios(tmp_path / "b.scen")


def test_audit_runs_a_movingai_scenario_file(tmp_path):
    from safetrack.cli import main

    rows = ["." * 24] * 12
    rows[5] = "." * 4 + "@" * 16 + "." * 4  # a wall to go around
    (tmp_path / "w.map").write_text("type octile\nheight 12\nwidth 24\nmap\n" + "\n".join(rows))
    (tmp_path / "w.scen").write_text(
        "version 1\n0\tw.map\t24\t12\t2\t9\t21\t2\t22.0\n0\tw.map\t24\t12\t21\t9\t2\t2\t22.0\n"
    )
    out = tmp_path / "audit"
    code = main(
        [
            "audit",
            "--scen",
            str(tmp_path / "w.scen"),
            "--runs",
            "2",
            "--jobs",
            "1",
            "--out",
            str(out),
            "--set",
            "simulation.t_max=40",
        ]
    )
    assert code == 0
    import csv

    with (out / "runs.csv").open(newline="") as fh:
        result = list(csv.DictReader(fh))
    assert [r["kind"] for r in result] == ["scen", "scen"]
    assert result[0]["world"].startswith("w.map (2.5, 2.5) -> (21.5, 9.5)")
    assert all(r["outcome"] == "reached" and r["collisions"] == "0" for r in result)
