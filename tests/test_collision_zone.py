"""The collision zone (``contact.collision_zone``): bodies touch walls and each other at a
gap of the zone, so that the fluid between them stays resolved by the mesh.

Without it a disk one cell from the floor and the left wall of a still cavity is thrown
about by its own forcing (max |v| 1.62 m/s, |F_h| 254 times its buoyant weight within
0.14 s: docs/method.md, "A collision zone"); with a zone of two cells the same disk
settles into the corner and rests there."""
from __future__ import annotations

import numpy as np
import pytest

from fdfem.scene.config import ConfigError
from fdfem.scene.schema import scene_from_dict
from fdfem.simulation import run_scene

R, H, ZONE = 0.004, 0.002, 0.004            # disk radius, mesh size, zone = 2 h
WEIGHT = (2000.0 - 1000.0) * 9.81 * np.pi * R ** 2    # buoyant weight per unit depth


def corner_scene(**extra) -> dict:
    """A disk 2.25 cells from the floor and the left wall of the still 0.1 m cavity."""
    scene = {
        "name": "corner-disk", "gravity": [0.0, -9.81],
        "mesh": {"builder": "cavity", "h": H, "params": {"side": 0.1}},
        "fluid": {"density": 1000.0, "viscosity": 1e-3},
        "flow": {"velocity": 1.0, "length": 0.1},
        "boundaries": {"lid": {"type": "moving_wall", "velocity": [0.0, 0.0]},
                       "walls": {"type": "wall"}},
        "time": {"scheme": "projection", "dt": 0.002, "t_end": 0.3},
        "body": {"p00": {"shape": "disk", "radius": R, "density": 2000.0,
                         "position": [R + 2.25 * H, R + 2.25 * H], "motion": "free"}},
        "contact": {"stiffness": 1e6, "restitution": 0.5, "friction": 0.3,
                    "collision_zone": ZONE},
        "output": {"fields": False, "plots": False},
    }
    for key, value in extra.items():
        scene[key] = {**scene.get(key, {}), **value}
    return scene


def test_a_disk_rests_in_a_corner_at_the_zone(shared_tmp_path):
    """150 steps: the disk settles 0.5 h onto the zone above the floor and rests there:
    every speed below 0.03 m/s (without the zone, from one cell: 1.62 m/s), at the end
    |v| < 1e-4, the contact carries the buoyant weight, and bodies.csv reports the
    physical gaps (the disk's own radius, not the DEM's r + zone / 2)."""
    result = run_scene(scene_from_dict(corner_scene()), shared_tmp_path / "run", overwrite=True,
                       progress=False)
    rows = np.genfromtxt(shared_tmp_path / "run" / "bodies.csv", delimiter=",", names=True)
    speed = np.hypot(rows["v_x"], rows["v_y"])
    assert np.all(np.isfinite(speed)) and speed.max() < 0.03
    assert speed[-1] < 1e-4
    assert rows["x_y"][-1] == pytest.approx(R + ZONE, abs=0.01 * R)     # on the zone
    assert rows["Fc_y"][-1] == pytest.approx(WEIGHT, rel=0.02)
    assert rows["gap_walls"][-1] == pytest.approx(ZONE, abs=0.01 * R)
    assert result["quantities"]["min_wall_gap"] > 0.95 * ZONE


@pytest.mark.parametrize("change, message", [
    ({"body": {"p00": {"shape": "impeller", "radius": R, "density": 2000.0,
                       "position": [0.05, 0.05], "motion": "free"}}}, "applies to disks and spheres"),
])
def test_the_zone_refuses_shapes_it_cannot_offset(change, message):
    scene = corner_scene()
    scene.update(change)
    with pytest.raises(ConfigError, match=message):
        from fdfem.dem.population import build_bodies
        build_bodies(scene_from_dict(scene), 2)


def test_the_zone_needs_a_fluid_mesh():
    from fdfem.dem.population import collision_zone
    scene = corner_scene()
    del scene["mesh"], scene["boundaries"]
    scene["dem"] = {"box": [[0, 0, 0], [0.1, 0.1, 0.1]]}
    with pytest.raises(ConfigError, match="without a fluid mesh"):
        collision_zone(scene_from_dict(scene))
