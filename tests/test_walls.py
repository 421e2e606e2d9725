"""Mesh walls as DEM contact partners: exact distances to plane and curved walls."""
import math

import numpy as np
import pytest

from fdfem.meshing import build_mesh
from fdfem.scene.schema import MeshConfig
from fdfem.coupling.mesh_walls import MeshWall


def test_distance_to_channel_walls_and_cylinder_2d():
    md = build_mesh(MeshConfig(builder="channel_cylinder", h=0.05, params={"order": 1}))
    walls = MeshWall(md.mesh, md.facet_tags, [md.tag("walls")])
    pts = np.array([[1.0, 0.1, 0], [1.5, 0.4, 0], [0.7, 0.205, 0]])
    d, n = walls.distance(pts)
    assert d == pytest.approx([0.1, 0.01, 0.205], abs=1e-12)
    assert n[0] == pytest.approx([0, 1, 0]) and n[1] == pytest.approx([0, -1, 0])
    cyl = MeshWall(md.mesh, md.facet_tags, [md.tag("cylinder")])
    d, n = cyl.distance(np.array([[0.2, 0.3, 0.0], [0.35, 0.2, 0.0]]))
    # the polygonal cylinder (h_cylinder = 0.01) lies within h^2/(8 r) of the circle
    assert d == pytest.approx([0.05, 0.1], abs=0.01 ** 2 / (8 * 0.05) + 1e-9)
    assert n[0] == pytest.approx([0, 1, 0], abs=1e-3) and n[1] == pytest.approx([1, 0, 0], abs=1e-3)


def test_distance_inside_3d_box_and_outside_sign():
    md = build_mesh(MeshConfig(builder="box", h=0.25, params={"closed": True}))
    w = MeshWall(md.mesh, md.facet_tags, [md.tag("walls")])
    d, n = w.distance(np.array([[0.5, 0.5, 0.1], [0.05, 0.5, 0.5], [0.9, 0.95, 0.5]]))
    assert d == pytest.approx([0.1, 0.05, 0.05], abs=1e-12)
    assert n[0] == pytest.approx([0, 0, 1]) and n[2] == pytest.approx([0, -1, 0])
    d, _ = w.distance(np.array([[0.5, 0.5, -0.02]]))   # a body centre pushed through the floor
    assert d[0] == pytest.approx(-0.02, abs=1e-12)


def test_a_lid_that_stops_stops_for_the_contact_and_an_offset_wall():
    """A moving_wall whose velocity depends on t: the DEM's wall takes it at the time
    the driver passes (``at_time``), not only at t = 0; ``offset`` (the collision zone)
    moves the wall into the fluid for the DEM."""
    from fdfem.coupling.mesh_walls import set_boundary_velocities
    from fdfem.scene.schema import scene_from_dict
    md = build_mesh(MeshConfig(builder="cavity", h=0.02, params={"side": 0.1}))
    scene = scene_from_dict({
        "mesh": {"builder": "cavity", "h": 0.02, "params": {"side": 0.1}},
        "boundaries": {"lid": {"type": "moving_wall", "velocity": ["where(t < 0.5, 2.0, 0.0)", 0]},
                       "walls": {"type": "wall"}},
        "body": {"b": {"shape": "disk", "radius": 0.01, "position": [0.05, 0.05]}}})
    tags = [md.tag("lid"), md.tag("walls")]
    wall = MeshWall(md.mesh, md.facet_tags, tags, offset=0.003)
    set_boundary_velocities([wall], scene, md.groups)
    under_lid = np.array([[0.05, 0.099, 0.0]])
    assert wall.velocity(under_lid)[0, 0] == pytest.approx(2.0)
    wall.at_time(0.7)
    assert wall.velocity(under_lid)[0, 0] == 0.0 and not wall.moving
    wall.at_time(0.2)
    assert wall.velocity(under_lid)[0, 0] == pytest.approx(2.0)
    d, _ = wall.distance(np.array([[0.05, 0.09, 0.0]]))
    assert d[0] == pytest.approx(0.01 - 0.003)
