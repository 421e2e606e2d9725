"""The walls of a box domain as DEM planes (fdfem.coupling.box_walls): the same distances
as the mesh facets, the lid's velocity followed in time, and the cases that must stay
mesh walls (a hole in the domain, a face only partly wall, a lid whose speed varies
along it)."""
import numpy as np
import pytest

from fdfem.coupling.box_walls import box_walls
from fdfem.coupling.mesh_walls import MeshWall, set_boundary_velocities
from fdfem.meshing import build_mesh
from fdfem.scene.schema import MeshConfig, scene_from_dict


def _cavity_scene(lid_velocity) -> dict:
    return {"mesh": {"builder": "cavity", "h": 0.02, "params": {"side": 0.1}},
            "boundaries": {"lid": {"type": "moving_wall", "velocity": lid_velocity},
                           "walls": {"type": "wall"}},
            "body": {"b": {"shape": "disk", "radius": 0.01, "position": [0.05, 0.05]}}}


def _cavity_walls(lid_velocity, offset: float = 0.0):
    scene = scene_from_dict(_cavity_scene(lid_velocity))
    md = build_mesh(scene.mesh)
    wall = MeshWall(md.mesh, md.facet_tags, [md.tag("lid"), md.tag("walls")], "lid+walls",
                    offset=offset)
    set_boundary_velocities([wall], scene, md.groups)
    return md, wall


def test_cavity_planes_give_the_mesh_distances_and_follow_a_lid_that_stops():
    md, wall = _cavity_walls(["where(t < 0.5, 2.0, 0.0)", 0], offset=0.003)
    box = box_walls(md.mesh, wall)
    assert box is not None and len(box.planes) == 4
    rng = np.random.default_rng(1)
    pts = np.zeros((200, 3))
    pts[:, :2] = rng.uniform(0.0, 0.1, (200, 2))
    d_planes = np.min([p.distance(pts)[0] for p in box.planes], axis=0)
    d_mesh, _ = wall.distance(pts)
    # a plane is offset like the mesh wall: distance to the nearest plane = mesh distance
    assert np.max(np.abs(d_planes - d_mesh)) < 1e-12
    lid = next(p for p in box.planes if p.normal[1] < 0)
    assert lid.point[1] == pytest.approx(0.1 - 0.003)
    assert lid.velocity_of_plane == pytest.approx([2.0, 0.0, 0.0])
    assert not any(p.moving for p in box.planes if p is not lid)
    box.at_time(0.7)
    assert not lid.moving
    box.at_time(0.2)
    assert lid.velocity_of_plane[0] == pytest.approx(2.0)


def test_what_stays_a_mesh_wall():
    # a lid whose speed varies along it
    md, wall = _cavity_walls(["16 * x**2 * (0.1 - x)**2 / 0.1**4", 0])
    assert box_walls(md.mesh, wall) is None
    # a hole in the domain (the cylinder's facets lie on no face of the box)
    md = build_mesh(MeshConfig(builder="channel_cylinder", h=0.05, params={"order": 1}))
    assert box_walls(md.mesh, MeshWall(md.mesh, md.facet_tags, [md.tag("walls")])) is None
    # a channel: its walls are the two whole faces y = 0 and y = H (inlet and outlet
    # are other faces)
    md = build_mesh(MeshConfig(builder="channel", h=0.1, params={"length": 1.0, "height": 0.4}))
    box = box_walls(md.mesh, MeshWall(md.mesh, md.facet_tags, [md.tag("walls")]))
    assert box is not None and sorted(p.name.split(":")[1] for p in box.planes) == ["y_max", "y_min"]


def test_closed_3d_box_has_six_planes():
    md = build_mesh(MeshConfig(builder="box", h=0.25, params={"closed": True}))
    wall = MeshWall(md.mesh, md.facet_tags, [md.tag("walls")])
    box = box_walls(md.mesh, wall)
    assert box is not None and len(box.planes) == 6
    pts = np.random.default_rng(2).uniform(0.0, 1.0, (100, 3))
    d_planes = np.min([p.distance(pts)[0] for p in box.planes], axis=0)
    assert np.max(np.abs(d_planes - wall.distance(pts)[0])) < 1e-12


def test_a_disk_in_the_corner_touches_both_walls():
    """A disk pressed into a corner of the cavity by gravity along the diagonal comes to
    rest on both walls: the planes give one contact each (the closest-facet search of a
    single mesh wall gives only one), so it sits at its radius from both."""
    from fdfem.dem.contact_law import ContactModel
    from fdfem.dem.massprops import disk_mass_properties
    from fdfem.dem.rigid import BodySpec, RigidBodies
    from fdfem.dem.system import DemSystem
    md, wall = _cavity_walls([0, 0])
    box = box_walls(md.mesh, wall)
    r = 0.005
    m, izz = disk_mass_properties(r, 2000.0)
    bodies = RigidBodies(2, [BodySpec("b", m, izz, (0.0052, 0.0052, 0.0), r)])
    model = ContactModel(stiffness=1e5, restitution=0.1, friction=0.3)
    dem = DemSystem(bodies, model, box.planes, (-9.81, -9.81, 0.0))
    for _ in range(200):
        dem.advance(0.001)
    assert dem.num_contacts == 2
    x, y = bodies.position[0, :2]
    sink = m * 9.81 / 1e5          # the spring's static overlap on each wall
    assert x == pytest.approx(r - sink, abs=0.05 * sink)
    assert y == pytest.approx(r - sink, abs=0.05 * sink)


def test_wall_gaps_of_round_bodies_from_the_planes():
    """WallGaps.round_gaps of a box's groups uses their planes: the same gaps as the
    closest-facet search, group by group (the lid alone, the other three sides)."""
    from fdfem.coupling.mesh_walls import WallGaps
    md, _ = _cavity_walls([1, 0])
    gaps = WallGaps(md.mesh, md.facet_tags, md.groups, ["lid", "walls"])
    assert sorted(gaps.planes) == ["lid", "walls"] and len(gaps.planes["walls"]) == 3
    centres = np.zeros((50, 3))
    centres[:, :2] = np.random.default_rng(3).uniform(0.0, 0.1, (50, 2))
    radius = np.full(50, 0.004)
    got = gaps.round_gaps(centres, radius)
    for name, wall in gaps.walls.items():
        assert np.max(np.abs(got[f"gap_{name}"] - (wall.distance(centres)[0] - radius))) < 1e-12
