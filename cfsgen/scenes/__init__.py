"""The two built-in scenes of docs/scenes.md as config defaults, and scenes from TOML files.

Values marked "our choice" are not given by the paper; they are ours and are
documented as such here and in the README.
"""

from __future__ import annotations

import math
from pathlib import Path

from cfsgen.config import (
    SVK,
    ConfigError,
    Box,
    Cylinder,
    Discretisation,
    Electrode,
    Geometry,
    Ogden,
    RoundElectrode,
    Scene,
    merge_tables,
    read_toml,
    validate_scene,
)

__all__ = ["arm", "round_arm", "actuator", "builtin_scene", "load_scene", "BUILTIN"]

mm = 1e-3
ROUND_DEFAULT_LEVEL = 1  # the round arm's mechanics level (see round_arm)


def arm() -> Scene:
    """Square soft arm, 100 x 100 x 1000 mm, 16 electrodes in 4 layers (paper case 1)."""
    electrodes = []
    for zc in (-125.0, -375.0, -625.0, -875.0):  # layer centres, layer 1 nearest the base
        z = ((zc - 52.5) * mm, (zc + 52.5) * mm)  # 105 mm tall
        s = (-15.0 * mm, 15.0 * mm)  # 30 mm wide, centred on the face
        for face in ("+x", "+y", "-x", "-y"):
            electrodes.append(Electrode(face=face, s=s, z=z))
    return Scene(
        name="arm",
        geometry=Geometry(
            body=Box(lo=(-50 * mm, -50 * mm, -1000 * mm), hi=(50 * mm, 50 * mm, 0.0)),
            clamp="z+",
            tip="z-",
        ),
        material=SVK(E=4.15e6, nu=0.022, density=1280.0, eps_r=3.0),
        electrodes=tuple(electrodes),
        layers=tuple(tuple(range(4 * k + 1, 4 * k + 5)) for k in range(4)),
        families=("bending", "twist_bend", "twist_elongate"),
        # Mechanics level 2 (3 x 3 x 15 quadratic cells), our choice: the
        # cheapest mesh found within 0.5 % of the finest level on every output
        # of every paper example (tip, plate force and moment, calibrated
        # readouts); level 1 (2 x 2 x 10, the former default) reads
        # the plate moment 1.2 % off on twist_elongate and twist_bend.  See
        # cfsgen.solvers.mechanics.mesh.SOLID_LEVELS and BENCHMARKS.md, "Mechanics".
        # Electrostatics: the surface boundary elements (our choice, measured: BENCHMARKS.md,
        # "Surface boundary elements"), at "surface-lean": calibrated readouts about 0.2 % of the
        # largest |c| from the converged solution (as close as "surface", at 0.6 times its time per
        # frame), where the air grid's default was 2.8 % off; the rest value extrapolated from
        # three refinements of the same solver.
        discretisation=Discretisation(level=2, electrostatics_level="surface-lean", rest_anchor="extrapolated"),
    )


def round_arm() -> Scene:
    """Round soft arm: a circular cylinder of the arm's length and cross-section area, 16 curved electrodes.

    OUR choice (the paper has no round arm; docs/scenes.md): radius 100 / sqrt(pi) mm (the
    square arm's 100 x 100 mm^2), length 1000 mm, the arm's material, clamp and tip faces and
    load families (the tip plate's centroid is again (0, 0, -1000) mm); the arm's 4 layers of 4
    electrodes, each 30 mm wide (arc length) and 105 mm tall at the arm's layer heights,
    centred at the azimuths of the arm's face order +x, +y, -x, -y (0, 90, 180, 270 deg).
    """
    radius = 100.0 * mm / math.sqrt(math.pi)
    electrodes = []
    for zc in (-125.0, -375.0, -625.0, -875.0):
        z = ((zc - 52.5) * mm, (zc + 52.5) * mm)
        for angle in (0.0, 90.0, 180.0, 270.0):
            electrodes.append(RoundElectrode(angle_deg=angle, width=30.0 * mm, z=z))
    return Scene(
        name="round_arm",
        geometry=Geometry(
            body=Box(lo=(-radius, -radius, -1000 * mm), hi=(radius, radius, 0.0)),
            clamp="z+",
            tip="z-",
            cylinder=Cylinder(radius=radius, electrodes=tuple(electrodes)),
        ),
        material=SVK(E=4.15e6, nu=0.022, density=1280.0, eps_r=3.0),
        electrodes=(),
        layers=tuple(tuple(range(4 * k + 1, 4 * k + 5)) for k in range(4)),
        families=("bending", "twist_bend", "twist_elongate"),
        # Mechanics level 1 (3 cells per quarter circle, 1 radial, 21 along; 12,513 dofs), our choice:
        # on the three paper examples every recorded output (tip, plate force and moment) within
        # 0.06 % of level 3 (81,225 dofs); level 0 reads twist_elongate's plate moment 0.38 % off
        # (cfsgen.solvers.mechanics.roundmesh.ROUND_LEVELS; docs/scenes.md, "Scene round_arm").
        # electrostatics: the surface boundary elements, as the arm's (the air grid is built round a box)
        discretisation=Discretisation(level=ROUND_DEFAULT_LEVEL, electrostatics_level="surface",
                                      rest_anchor="extrapolated"),
    )


# Ogden constants of the actuator: OUR choice, the paper gives none.
# Material: Smooth-On Dragon Skin 30 (Shore 30A), a platinum casting silicone
# widely used for pneumatic soft actuators with walls of a few mm.  We chose
# it over the softer Ecoflex 00-30 (G = 15 kPa) because with Ecoflex this
# 3 mm-walled box balloons at 1-53 Pa gauge, while the lumped-gas model and the
# paper's actuator assume gauge pressures of order kPa.  The database below has
# no Smooth-Sil, Sylgard 184 or Elastosil; of the grades common for cast
# pneumatic actuators (Ecoflex, Dragon Skin 10/20/30) Dragon Skin 30 is the
# stiffest, with data to failure; the stiffer entries (SortaClear 40, RTV615)
# are clear mould-making / potting grades.  Even so the default inflation
# gives only 13 Pa (frame 1) .. 489 Pa (frame 20; uniform mechanics level 0 with
# selective reduced integration, 14 .. 566 Pa fully integrated; 12 .. 450 Pa on the
# graded default mesh, about 442 Pa converged): the admitted air, not the
# pressure, is prescribed, and the flat 3 mm walls are compliant in bending
# (see cfsgen/bench/studies/flowcheck.py for what that means for skipping the flow).
# The constants are OUR least-squares fit (we found no published Ogden table we
# could verify) of the incompressible uniaxial true stress
#     sigma = sum_p mu_p (l^a_p - l^(-a_p/2)),  every mu_p a_p > 0,
# to the PUBLISHED tensile data of L. Marechal, P. Balland, L. Lindenroth,
# F. Petrou, C. Kontovounisios, F. Bello, "Toward a Common Framework and
# Database of Materials for Soft Robotics", Soft Robotics 8(3):284-297 (2021;
# online 2020), doi:10.1089/soro.2019.0115: file
# "Tensile-Tests-Data/Dragon Skin 30.csv" of their Soft Robotics Materials
# Database (github.com/LucMarechal/Soft-Robotics-Materials-Database, file as
# of commit 7fed34ec741800eb371f30721fec9c3fd334b64c, unchanged at 8ff66c3b;
# ASTM D412 die C, 450 mm/min, pull to failure at l = 8.1, crosshead strain,
# "True Stress" column against l = 1 + "Engineering Strain").
# Fit range 1.07 <= l <= 2 (40 points; points below l = 1.07 are the
# crosshead toe region).  The actuator's walls stay within principal stretches
# 0.95..1.07 up to frame 20 of the default inflation (mechanics level 0), so
# what matters is the initial modulus; there the fit is +5 % over the data at
# l = 1.09 and +11 % at l = 1.07 (+26 % in the toe, l = 1.045).  With
# mu_p a_p > 0 the 2- and 3-term least-squares optima coincide with ONE term
# (the extra mu_p go to 0 on the constraint boundary), so one term is kept.
# Fit error on 1.07 <= l <= 2: rms 0.17 % of the peak stress (1.4 kPa), largest
# relative error 4.7 % (at l = 1.09), <= 1.3 % for l >= 1.2.  Outside the
# range it over-predicts (+9 % at l = 3, +55 % at l = 6): not for large strain.
# Fitting 1.07 <= l <= 6 instead gives G = 236 kPa, 44 % too stiff at small
# strain, which is what matters here.  Initial shear modulus
# G = sum(mu alpha)/2 = 168.9 kPa (E = 3G = 507 kPa).
OGDEN_MU = (110945.6,)  # Pa
OGDEN_ALPHA = (3.0455,)
OGDEN_SHEAR = 0.5 * sum(m * a for m, a in zip(OGDEN_MU, OGDEN_ALPHA))
# Bulk modulus for nu = 0.49 (our choice; the paper's K = 4.157e4 MPa would
# mean nu = 0.9999998, not physically plausible for silicone):
# K = 2 G (1 + nu) / (3 (1 - 2 nu)).
OGDEN_BULK = 2 * OGDEN_SHEAR * (1 + 0.49) / (3 * (1 - 2 * 0.49))


def actuator() -> Scene:
    """Pneumatic single-chamber actuator, 60 x 20 x 130 mm, 8 electrodes (paper case 2)."""
    electrodes = []
    for z in ((10 * mm, 60 * mm), (70 * mm, 120 * mm)):
        electrodes += [
            Electrode(face="+y", s=(-23 * mm, -7 * mm), z=z),  # e1, top
            Electrode(face="+y", s=(7 * mm, 23 * mm), z=z),  # e2, top
            Electrode(face="-y", s=(7 * mm, 23 * mm), z=z),  # e3, bottom
            Electrode(face="-y", s=(-23 * mm, -7 * mm), z=z),  # e4, bottom
        ]
    return Scene(
        name="actuator",
        geometry=Geometry(
            body=Box(lo=(-30 * mm, -10 * mm, 0.0), hi=(30 * mm, 10 * mm, 130 * mm)),
            chamber=Box(lo=(-27 * mm, -7 * mm, 3 * mm), hi=(27 * mm, 7 * mm, 127 * mm)),
            clamp="z-",
            tip="z+",
        ),
        material=Ogden(mu=OGDEN_MU, alpha=OGDEN_ALPHA, bulk=OGDEN_BULK, density=1000.0, eps_r=3.0),
        electrodes=tuple(electrodes),
        layers=((1, 2, 3, 4), (5, 6, 7, 8)),
        families=("inflation",),
        # Our choice, measured by cfs-bench mechanics --scene actuator (every
        # recorded output against a finer graded mesh; BENCHMARKS.md, "Actuator
        # mechanics: graded towards the chamber's edges"): the walls meet at
        # re-entrant edges where the stresses are singular, so level 0's cells,
        # graded there in three halvings (1.5 mm at the edges, 12 mm between),
        # read the gauge pressure about five times closer than uniform level 0
        # and closer than uniform level 1, at fewer unknowns than level 1.
        # Electrostatics: the surface boundary elements at `surface` (panels no wider than two wall
        # thicknesses: SurfaceSettings.h_sheet), our choice, measured by cfs-bench surface --scene
        # actuator (BENCHMARKS.md, "Surface boundary elements", the actuator): the cheapest level within
        # the calibrated target of its converged refinements, where the air grid is not.  The rest value
        # is the solver's own at its three refinements, extrapolated where their order is in range,
        # else the finest (checked there against the flat-panel solver's open-space value).
        discretisation=Discretisation(level=0, corner_grading=3, electrostatics_level="surface",
                                      rest_anchor="extrapolated"),
    )


BUILTIN = {"arm": arm, "actuator": actuator, "round_arm": round_arm}


def builtin_scene(name: str) -> Scene:
    """The built-in scene called ``name`` (``"arm"``, ``"actuator"`` or ``"round_arm"``)."""
    try:
        return BUILTIN[name]()
    except KeyError:
        raise KeyError(f"unknown scene {name!r}; known: {sorted(BUILTIN)}") from None


def load_scene(path: str | Path) -> Scene:
    """Load a scene from a TOML file.

    The file either holds a complete scene, or names a built-in scene with
    ``base = "arm"`` and overrides some of its tables (merged recursively).
    A relative ``geometry.mesh.path`` is relative to the TOML file's folder (made absolute here,
    so that a worker process in another folder reads the same file).  A file that sets
    ``geometry.mesh`` over a base drops the base's ``geometry.chamber`` (the file's 'chamber'
    group is the chamber) and the base's ``discretisation.corner_grading`` (which grades the
    built-in box mesh only; a file that sets it itself is refused by the scene's validation).
    """
    path = Path(path)
    data = read_toml(path, "config file")
    base = data.pop("base", None)
    if base is not None:
        try:
            base_data = builtin_scene(base).model_dump(mode="python")
        except KeyError as err:
            raise ConfigError(f"invalid configuration in {path}:\n  base: {err.args[0]}") from None
        if isinstance(data.get("geometry"), dict) and "mesh" in data["geometry"]:
            # a body from a file takes its chamber from the file's 'chamber' group, and TOML cannot
            # unset the base's box chamber (it has no null)
            base_data["geometry"].pop("chamber", None)
            base_data["discretisation"]["corner_grading"] = 0
        data = merge_tables(base_data, data)
    mesh = data.get("geometry", {}).get("mesh") if isinstance(data.get("geometry"), dict) else None
    if isinstance(mesh, dict) and isinstance(mesh.get("path"), str) and mesh["path"] and not Path(mesh["path"]).is_absolute():
        data["geometry"] = {**data["geometry"], "mesh": {**mesh, "path": str((path.parent / mesh["path"]).absolute())}}
    return validate_scene(data, str(path))
