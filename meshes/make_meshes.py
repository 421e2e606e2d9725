"""Write the body surface files shipped in meshes/ (run from anywhere; idempotent).

    sphere.stl      icosphere (1280 triangles) of radius 0.5
    cube.obj        unit cube (edge 1), 12 triangles
    impeller.stl    4-blade impeller, tip radius 0.5, hub 0.15, blades 0.075 wide,
                    extruded to length 0.2 (fdfem.shapes.impeller_polygon)
    impeller2d.csv  the same impeller's 2D outline, "x,y" rows (shape = 'mesh' in 2D)

All are centred at their centre of mass, in the units of the scene they are used in
(scale them with ``params.scale``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from fdfem.shapes import extrude_polygon, impeller_polygon

HERE = Path(__file__).resolve().parent


def main() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    sphere.export(HERE / "sphere.stl")
    trimesh.creation.box(extents=[1.0, 1.0, 1.0]).export(HERE / "cube.obj")
    outline = impeller_polygon(0.5, blades=4, hub_radius=0.15, blade_thickness=0.075)
    v, f = extrude_polygon(outline, 0.2)
    trimesh.Trimesh(v, f, process=True).export(HERE / "impeller.stl")
    np.savetxt(HERE / "impeller2d.csv", outline, delimiter=",", fmt="%.12g",
               header="x,y: outline of a 4-blade impeller, tip radius 0.5 (fdfem.shapes)")
    for p in sorted(HERE.glob("*.*")):
        if p.suffix != ".py":
            print(p.name, p.stat().st_size, "bytes")


if __name__ == "__main__":
    main()
