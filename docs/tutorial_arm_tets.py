"""Build the box arm from gmsh's own unstructured 10-node tetrahedra, ready for cfsgen (docs/tutorial.md).

The arm is the built-in one (docs/scenes.md): a 100 mm x 100 mm x 1000 mm
box clamped at its top face (z = 0), with 4 layers of 4 electrodes of
30 mm x 105 mm, one in the middle of each side face. Here the electrodes
are rectangles fused into the side faces with ``fragment`` (no cuts
through the body), so gmsh meshes the box with unstructured tetrahedra
whose faces follow every electrode edge. The body, the electrodes, the
clamp and the tip become gmsh physical groups named as cfsgen reads them
(docs/meshes.md); the mesh is written as 10-node tetrahedra in MSH 4.1, in
mm, and beside it the scene config that names the file.

Run it with ``python docs/tutorial_arm_tets.py --out arm_tets.msh``;
``--cell-mm`` sets the largest cell size (default 40 mm).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import gmsh

SIDE, LENGTH = 100.0, 1000.0  # mm: the arm's square section and its length, along -z
ELECTRODE_WIDTH = 30.0  # mm, centred on each side face
LAYERS_Z = [(-177.5, -72.5), (-427.5, -322.5), (-677.5, -572.5), (-927.5, -822.5)]  # mm: each layer's electrodes
FACES = ["+x", "+y", "-x", "-y"]  # electrode order in a layer, as on the built-in arm


def _electrode_rectangle(face: str, z0: float, z1: float) -> int:
    """A rectangle lying in the side face ``face`` between heights z0 and z1 (mm)."""
    occ = gmsh.model.occ
    r = occ.addRectangle(-ELECTRODE_WIDTH / 2, z0, 0, ELECTRODE_WIDTH, z1 - z0)  # in the xy plane, y standing for z
    occ.rotate([(2, r)], 0, 0, 0, 1, 0, 0, math.pi / 2)  # now in the xz plane (y = 0), its y now z
    sign = 1.0 if face[0] == "+" else -1.0
    if face[1] == "x":
        occ.rotate([(2, r)], 0, 0, 0, 0, 0, 1, math.pi / 2)  # the yz plane (x = 0)
        occ.translate([(2, r)], sign * SIDE / 2, 0, 0)
    else:
        occ.translate([(2, r)], 0, sign * SIDE / 2, 0)
    return r


def build(cell_mm: float) -> None:
    """The arm's geometry, groups and second-order tetrahedral mesh in the current gmsh model."""
    occ = gmsh.model.occ
    box = occ.addBox(-SIDE / 2, -SIDE / 2, -LENGTH, SIDE, SIDE, LENGTH)
    rects = [_electrode_rectangle(face, z0, z1) for z0, z1 in LAYERS_Z for face in FACES]
    # fuse the rectangles into the box's faces: each side face is split into its electrodes and the rest
    occ.fragment([(3, box)], [(2, r) for r in rects])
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
                  and abs(_centre(t)[axis] - sign * SIDE / 2) < 1e-6]
            assert len(on) == 1, (face, z0, on)  # one face of the fragmented box per electrode
            gmsh.model.addPhysicalGroup(2, on, name=f"electrode_{number}")
            number += 1

    gmsh.option.setNumber("Mesh.MeshSizeMax", cell_mm)
    gmsh.option.setNumber("Mesh.ElementOrder", 2)
    gmsh.option.setNumber("Mesh.SecondOrderIncomplete", 0)  # complete second order: 10-node tetrahedra
    gmsh.option.setNumber("Mesh.SecondOrderLinear", 1)  # straight-sided cells (the faces are planes)
    gmsh.model.mesh.generate(3)
    tets, _ = gmsh.model.mesh.getElementsByType(11)  # 10-node tetrahedra
    quality = gmsh.model.mesh.getElementQualities(tets, "minSICN")
    print(f"{len(tets)} tetrahedra, smallest scaled Jacobian {quality.min():.2f}")


def _centre(surface: int) -> tuple[float, float, float]:
    return gmsh.model.occ.getCenterOfMass(2, surface)


CONFIG = """\
# The box arm of docs/tutorial.md as gmsh's unstructured tetrahedra ({mesh}): the built-in
# arm's material, layers and load families.
base = "arm"
name = "arm_tets"
electrodes = []   # the electrodes are the mesh file's groups
[geometry.mesh]
path = "{mesh}"
unit = "mm"
[discretisation]
electrostatics_level = "surface"
rest_anchor = "none"   # the solver's own rest readouts
"""


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("arm_tets.msh"), help="mesh file to write (MSH 4.1, mm)")
    ap.add_argument("--cell-mm", type=float, default=40.0, help="largest cell size, mm")
    args = ap.parse_args(argv)
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("arm_tets")
        build(args.cell_mm)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        gmsh.write(str(args.out))
    finally:
        gmsh.finalize()
    config = args.out.with_suffix(".toml")
    config.write_text(CONFIG.format(mesh=args.out.name))
    print(f"wrote {args.out} and {config}")
    return config


if __name__ == "__main__":
    main()
