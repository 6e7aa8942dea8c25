"""Build a tapered soft trunk with 16 electrodes in gmsh, ready for cfsgen (docs/tutorial.md).

The trunk hangs from its clamped top face (z = 0) and tapers from a 120 mm
square there to an 80 mm square at its free tip (z = -1000 mm). It carries
the box arm's sensor layout: 4 layers of 4 electrodes, 30 mm x 105 mm, one
in the middle of each side face, at the arm's heights. The body, the
electrodes, the clamp and the tip become gmsh physical groups named as
cfsgen reads them (docs/meshes.md), and the mesh is written as 27-node
hexahedra in MSH 4.1, in mm. Beside it the script writes the scene config
that names the file.

Run it with ``python docs/tutorial_trunk.py --out trunk.msh``; ``--cell-mm``
sets the largest cell size along the trunk (default 70 mm, about the box
arm's default mechanics mesh).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import gmsh

LENGTH = 1000.0  # mm, along -z
TOP, TIP = 120.0, 80.0  # mm: side of the square section at the clamp and at the tip
ELECTRODE_WIDTH = 30.0  # mm, centred on each side face
LAYERS_Z = [(-177.5, -72.5), (-427.5, -322.5), (-677.5, -572.5), (-927.5, -822.5)]  # mm: each layer's electrodes
FACES = ["+x", "+y", "-x", "-y"]  # electrode order in a layer, as on the box arm


def half_side(z: float) -> float:
    """Half the side of the section at height z (mm); the taper is linear."""
    return 0.5 * (TOP + (TIP - TOP) * (-z / LENGTH))


def build(cell_mm: float) -> None:
    """The trunk's geometry, groups and second-order hexahedral mesh in the current gmsh model."""
    occ = gmsh.model.occ
    # the body: a loft between the clamp's and the tip's squares (a straight-sided frustum)
    loops = []
    for z in (0.0, -LENGTH):
        h = half_side(z)
        loops.append(occ.addWire([occ.addLine(occ.addPoint(x0, y0, z), occ.addPoint(x1, y1, z))
                                  for (x0, y0), (x1, y1) in _square_edges(h)]))
    body = occ.addThruSections(loops, makeSolid=True, makeRuled=True)
    # cut the body along every electrode edge, so that each electrode is a union of mesh faces:
    # horizontal planes at the layers' heights, vertical planes at the electrodes' sides
    big = 2 * TOP
    cuts = [occ.addRectangle(-big / 2, -big / 2, z, big, big) for z0z1 in LAYERS_Z for z in z0z1]
    for s in (-ELECTRODE_WIDTH / 2, ELECTRODE_WIDTH / 2):
        for axis in ("x", "y"):
            r = occ.addRectangle(-big / 2, -LENGTH - 10, 0, big, LENGTH + 20)  # in the xy plane, then turned
            occ.rotate([(2, r)], 0, 0, 0, 1, 0, 0, math.pi / 2)  # now the xz plane (y = 0)
            if axis == "x":
                occ.rotate([(2, r)], 0, 0, 0, 0, 0, 1, math.pi / 2)  # the yz plane (x = 0)
                occ.translate([(2, r)], s, 0, 0)
            else:
                occ.translate([(2, r)], 0, s, 0)
            cuts.append(r)
    occ.fragment([(3, v) for (_, v) in body], [(2, c) for c in cuts])
    occ.synchronize()
    # the pieces of the cutting planes outside the body bound no volume: remove them
    inside = {t for (_, t) in gmsh.model.getBoundary(gmsh.model.getEntities(3), combined=False, oriented=False)}
    occ.remove([(2, t) for (_, t) in gmsh.model.getEntities(2) if t not in inside], recursive=True)
    occ.synchronize()

    volumes = [t for (_, t) in gmsh.model.getEntities(3)]
    outer = [t for (_, t) in gmsh.model.getBoundary([(3, v) for v in volumes], combined=True, oriented=False)]
    gmsh.model.addPhysicalGroup(3, volumes, name="body")
    gmsh.model.addPhysicalGroup(2, [t for t in outer if _centre(t)[2] > -1e-6], name="clamp")
    gmsh.model.addPhysicalGroup(2, [t for t in outer if _centre(t)[2] < -LENGTH + 1e-6], name="tip")
    number = 1
    for z0, z1 in LAYERS_Z:
        for face in FACES:
            axis, sign = "xy".index(face[1]), 1.0 if face[0] == "+" else -1.0
            on = [t for t in outer if z0 < _centre(t)[2] < z1 and abs(_centre(t)[1 - axis]) < ELECTRODE_WIDTH / 2
                  and sign * _centre(t)[axis] > 0.9 * half_side(_centre(t)[2])]
            assert len(on) == 1, (face, z0, on)  # one face of the cut body per electrode
            gmsh.model.addPhysicalGroup(2, on, name=f"electrode_{number}")
            number += 1

    # a structured mesh: every piece of the cut body is a six-sided block, meshed as hexahedra
    gmsh.option.setNumber("Mesh.MeshSizeMax", cell_mm)
    gmsh.model.mesh.setTransfiniteAutomatic(recombine=True)
    gmsh.option.setNumber("Mesh.ElementOrder", 2)
    gmsh.option.setNumber("Mesh.SecondOrderIncomplete", 0)  # 27-node hexahedra, as cfsgen needs
    gmsh.option.setNumber("Mesh.SecondOrderLinear", 1)  # straight-sided cells (the body's faces are planes)
    gmsh.model.mesh.generate(3)


def _square_edges(h: float):
    corners = [(h, h), (-h, h), (-h, -h), (h, -h)]
    return [(corners[k], corners[(k + 1) % 4]) for k in range(4)]


def _centre(surface: int) -> tuple[float, float, float]:
    return gmsh.model.occ.getCenterOfMass(2, surface)


CONFIG = """\
# The tapered trunk of docs/tutorial.md: the box arm's material, layers and load
# families on the body of {mesh}.
base = "arm"
name = "trunk"
electrodes = []   # the electrodes are the mesh file's groups
[geometry]
body = {{ lo = [{lo}, {lo}, -1.0], hi = [{hi}, {hi}, 0.0] }}   # m: the mesh's bounding box
[geometry.mesh]
path = "{mesh}"
unit = "mm"
[discretisation]
electrostatics_level = "surface"
rest_anchor = "none"   # the solver's own rest readouts
"""


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("trunk.msh"), help="mesh file to write (MSH 4.1, mm)")
    ap.add_argument("--cell-mm", type=float, default=70.0, help="largest cell size, mm")
    args = ap.parse_args(argv)
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("trunk")
        build(args.cell_mm)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        gmsh.write(str(args.out))
    finally:
        gmsh.finalize()
    config = args.out.with_suffix(".toml")
    config.write_text(CONFIG.format(mesh=args.out.name, lo=-TOP / 2000, hi=TOP / 2000))
    print(f"wrote {args.out} and {config}")
    return config


if __name__ == "__main__":
    main()
