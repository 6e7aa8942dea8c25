"""The scene: geometry, material, electrodes, readout layers, discretisation (SI units)."""

from __future__ import annotations

import hashlib
import json
import math as _math
from dataclasses import dataclass
from typing import Annotated, Literal, Union

from pydantic import BaseModel, Field, ValidationError, field_validator, model_serializer, model_validator

from cfsgen.config.base import ConfigError, Frozen, format_validation_error
from cfsgen.config.loads import FAMILIES

__all__ = ["Box", "MeshFile", "Cylinder", "RoundElectrode", "Geometry", "SVK", "NeoHookean", "Ogden", "Material", "Electrode", "ElectrodePlacement", "Discretisation",
           "Scene", "ES_LEVEL_NAMES", "SURFACE_LEVEL_NAMES", "FORMER_LEVEL_NAMES", "RETIRED_LEVEL_NAMES", "check_level_name", "config_hash",
           "validate_scene"]


# --------------------------------------------------------------------- geometry
class Box(Frozen):
    """Axis-aligned box ``[lo, hi]`` in m."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    @model_validator(mode="after")
    def _ordered(self) -> "Box":
        for k, (a, b) in enumerate(zip(self.lo, self.hi)):
            if not b > a:
                raise ValueError(f"hi[{k}] = {b} must exceed lo[{k}] = {a}")
        return self

    @property
    def size(self) -> tuple[float, float, float]:
        return tuple(b - a for a, b in zip(self.lo, self.hi))  # type: ignore[return-value]

    @property
    def centre(self) -> tuple[float, float, float]:
        return tuple(0.5 * (a + b) for a, b in zip(self.lo, self.hi))  # type: ignore[return-value]


class MeshFile(Frozen):
    """The body's mesh from a gmsh MSH 4.1 file (docs/meshes.md): 27-node hexahedra or 10-node tetrahedra with the
    physical groups ``body``, ``clamp``, ``tip``, ``electrode_1`` .. ``electrode_N`` and an
    optional ``chamber``.  ``unit`` is the length unit of the file's coordinates and has no
    default: a file in mm read as m would be a body a thousand times too large.  The file is
    read and checked by :mod:`cfsgen.solvers.mechanics.meshfile`."""

    path: str = Field(..., min_length=1, description="the .msh file (relative to the scene's TOML file)")
    unit: Literal["m", "mm"] | None = Field(None, validate_default=True, description="length unit of the file's coordinates")

    @field_validator("unit")
    @classmethod
    def _unit_given(cls, v, info):
        if v is None:
            raise ValueError(f"mesh file {info.data.get('path', '?')}: the length unit of its coordinates is missing; "
                             "write unit = \"m\" or unit = \"mm\"")
        return v


class RoundElectrode(Frozen):
    """A curved electrode on a cylinder's mantle: the azimuths within half its arc ``width`` (m,
    along the circle) of ``angle_deg`` (its centre, from +x towards +y), over ``z`` (m)."""

    angle_deg: float
    width: float = Field(..., gt=0, description="arc length, m")
    z: tuple[float, float]

    @field_validator("z")
    @classmethod
    def _range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not v[1] > v[0]:
            raise ValueError(f"range {v} must have max > min")
        return v


class Cylinder(Frozen):
    """A solid circular cylinder on the z axis (x = y = 0) of ``radius`` (m), spanning
    ``geometry.body``'s z range (``body`` must be its bounding box), with curved
    electrodes on its mantle, numbered from 1 in this order.  Meshed by
    :mod:`cfsgen.solvers.mechanics.roundmesh` (curved 27-node hexahedra)."""

    radius: float = Field(..., gt=0, description="m")
    electrodes: tuple[RoundElectrode, ...] = ()


class Geometry(Frozen):
    """A box-shaped body, optionally hollowed by one closed box chamber, or a body from a mesh file.

    ``clamp`` names the clamped face and ``tip`` the end-effector face
    (``"z-"`` is the face z = lo[2], ``"z+"`` the face z = hi[2]).  With
    ``mesh``, the body, its clamp, tip and electrodes are the file's
    physical groups, and ``body`` must be the mesh's bounding box (checked
    when the file is read); ``clamp``, ``tip`` and the mechanics level are
    then not used.
    """

    body: Box
    chamber: Box | None = None
    clamp: Literal["z-", "z+"] = "z+"
    tip: Literal["z-", "z+"] = "z-"
    mesh: MeshFile | None = None
    cylinder: Cylinder | None = None

    @model_serializer(mode="wrap")
    def _no_mesh_no_key(self, handler):
        # a box body dumps (and so hashes: config_hash, caches, datasets) as before ``mesh`` and ``cylinder`` existed
        data = handler(self)
        for key in ("mesh", "cylinder"):
            if getattr(self, key) is None:
                data.pop(key, None)
        return data

    @model_validator(mode="after")
    def _chamber_inside(self) -> "Geometry":
        if self.clamp == self.tip:
            raise ValueError("clamp and tip must be different faces")
        if self.mesh is not None and self.chamber is not None:
            raise ValueError("chamber: a body from a mesh file takes its chamber from the file's 'chamber' group; "
                             "remove geometry.chamber")
        if self.cylinder is not None:
            _check_cylinder(self)
        if self.chamber is not None:
            for k in range(3):
                if not (self.body.lo[k] < self.chamber.lo[k] and self.chamber.hi[k] < self.body.hi[k]):
                    raise ValueError(f"chamber must lie strictly inside the body along axis {k}")
        return self


def _check_cylinder(g: "Geometry") -> None:
    """A cylinder body: no chamber nor mesh file, ``body`` its bounding box, electrodes on the mantle and apart."""
    c = g.cylinder
    if g.mesh is not None or g.chamber is not None:
        raise ValueError("cylinder: a cylinder body takes no geometry.mesh nor geometry.chamber")
    R, (z0, z1) = c.radius, (g.body.lo[2], g.body.hi[2])
    box = ((-R, -R, z0), (R, R, z1))
    if max(abs(a - b) for a, b in zip(g.body.lo + g.body.hi, box[0] + box[1])) > 1e-12:
        raise ValueError(f"body: a cylinder of radius {R} m must have body lo = {box[0]}, hi = {box[1]} (its bounding box)")
    half = [0.5 * e.width / R for e in c.electrodes]
    for n, e in enumerate(c.electrodes):
        if e.z[0] < z0 - 1e-12 or e.z[1] > z1 + 1e-12:
            raise ValueError(f"cylinder.electrodes[{n}].z = {e.z} lies off the body's z range ({z0}, {z1})")
        if 2 * half[n] >= _math.pi:
            raise ValueError(f"cylinder.electrodes[{n}].width = {e.width} m: an electrode spans less than half the circle")
        for m in range(n):
            o = c.electrodes[m]
            gap = abs((e.angle_deg - o.angle_deg + 180.0) % 360.0 - 180.0) * _math.pi / 180
            if _overlap(o.z, e.z) and gap < half[n] + half[m] - 1e-12:
                raise ValueError(f"cylinder.electrodes[{n}] overlaps cylinder.electrodes[{m}]")


# -------------------------------------------------------------------- materials
class _Elastic(Frozen):
    density: float = Field(1280.0, gt=0, description="kg/m^3")
    eps_r: float = Field(3.0, gt=0, description="relative permittivity")


class _ENu(_Elastic):
    E: float = Field(..., gt=0, description="Young's modulus, Pa")
    nu: float = Field(..., gt=-1.0, lt=0.5, description="Poisson's ratio")

    @property
    def lame(self) -> tuple[float, float]:
        """(lambda, mu) in Pa."""
        lam = self.E * self.nu / ((1 + self.nu) * (1 - 2 * self.nu))
        mu = self.E / (2 * (1 + self.nu))
        return lam, mu


class SVK(_ENu):
    """St Venant-Kirchhoff: S = lambda tr(E) I + 2 mu E (paper Eq. 3 on Green strain)."""

    model: Literal["svk"] = "svk"


class NeoHookean(_ENu):
    """Compressible neo-Hookean, W = mu/2 (I1 - 3) - mu ln J + lambda/2 (ln J)^2."""

    model: Literal["neo_hookean"] = "neo_hookean"


class Ogden(_Elastic):
    """Nearly incompressible Ogden model with a volumetric penalty.

    W = sum_p mu_p / alpha_p (l1b^a + l2b^a + l3b^a - 3) + bulk / 2 (J - 1)^2
    with the isochoric stretches lib = J^(-1/3) li.  ``mu`` in Pa; the initial
    shear modulus is sum(mu_p alpha_p) / 2.
    """

    model: Literal["ogden"] = "ogden"
    mu: tuple[float, ...]
    alpha: tuple[float, ...]
    bulk: float = Field(..., gt=0, description="bulk modulus, Pa")

    @model_validator(mode="after")
    def _stable(self) -> "Ogden":
        if len(self.mu) != len(self.alpha) or not self.mu:
            raise ValueError("mu and alpha must be non-empty and of equal length")
        if any(a == 0 for a in self.alpha):
            raise ValueError("alpha: every exponent must be non-zero")
        if any(m * a <= 0 for m, a in zip(self.mu, self.alpha)):
            raise ValueError("mu, alpha: each term needs mu_p * alpha_p > 0 (stability)")
        return self

    @property
    def shear_modulus(self) -> float:
        return 0.5 * sum(m * a for m, a in zip(self.mu, self.alpha))

    @property
    def poisson_ratio(self) -> float:
        G, K = self.shear_modulus, self.bulk
        return (3 * K - 2 * G) / (2 * (3 * K + G))


Material = Annotated[Union[SVK, NeoHookean, Ogden], Field(discriminator="model")]


# ------------------------------------------------------------------- electrodes
Face = Literal["+x", "-x", "+y", "-y"]


class Electrode(Frozen):
    """A rectangular electrode bonded to a side face of the body.

    ``s`` is the in-face coordinate across the face (y on the +-x faces, x on
    the +-y faces) and ``z`` the coordinate along the body; both ranges in m.
    """

    face: Face
    s: tuple[float, float]
    z: tuple[float, float]

    @field_validator("s", "z")
    @classmethod
    def _range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not v[1] > v[0]:
            raise ValueError(f"range {v} must have max > min")
        return v


@dataclass(frozen=True)
class ElectrodePlacement:
    """Where an electrode lies on the body at rest (m): the reading of its ``face``, ``s`` and ``z``.

    The electrode is the rectangle ``s`` x ``z`` of the plane ``x[normal_axis] = plane``, ``s`` along
    ``s_axis`` and ``z`` along axis 2; ``sign`` is that of the face's outward normal on ``normal_axis``.
    Made by :meth:`Scene.electrode_placements`, the one place a face name becomes coordinates.
    """

    normal_axis: int
    sign: int
    plane: float
    s_axis: int
    s: tuple[float, float]
    z: tuple[float, float]

    @property
    def lo(self) -> tuple[float, float, float]:
        """The low corner of the electrode's (flat) bounding box."""
        return self._corner(0)

    @property
    def hi(self) -> tuple[float, float, float]:
        """The high corner of the electrode's (flat) bounding box."""
        return self._corner(1)

    def _corner(self, k: int) -> tuple[float, float, float]:
        c = [0.0, 0.0, 0.0]
        c[self.normal_axis], c[self.s_axis], c[2] = self.plane, self.s[k], self.z[k]
        return tuple(c)  # type: ignore[return-value]


# --------------------------------------------------------------- discretisation
# The electrostatics presets a config may name, coarse to fine.  Their settings are the
# table of cfsgen.solvers.electrostatics.levels (which checks that it has exactly these
# rows); the names live here so that validating a config needs no solver.  A name says
# what the level is: "h<mm>" is the body cell size h on the arm (chamber scenes scale it,
# see the table), "-sparse" one grading line per edge and wide air shells, "-coarsened"
# far air shells coarsened with hanging nodes.
ES_LEVEL_NAMES = ("h20-sparse-coarsened", "h20-sparse", "h20", "h12.5", "h7", "h5", "h3.5")
# The surface boundary element solver's presets (cfsgen.solvers.bem.surface_levels): no air
# at all, panels on the mechanics' own boundary faces; "-x2", "-x4" halve every panel once, twice;
# "-lean" makes every panel sqrt(2) times larger (the arm's default: half the cost, the same error).
SURFACE_LEVEL_NAMES = ("surface-lean", "surface", "surface-x2", "surface-x4")
#: The former names of the same presets (BENCHMARKS.md, "Level names": its older sections use them).
FORMER_LEVEL_NAMES = {"lean": "h20-sparse-coarsened", "fast": "h20-sparse", "draft": "h20", "coarse": "h12.5",
                      "medium": "h7", "fine": "h5", "finest": "h3.5"}
# Names that meant a level once, refused with what to write instead rather than
# re-pointed: a config naming one must not change meaning without its author noticing.
RETIRED_LEVEL_NAMES = {
    "default": "'default' is no longer a level name: the default is now 'h20-sparse-coarsened'; "
               "the former default is 'h12.5'",
    **{old: f"{old!r} is no longer a level name: the same level is now {new!r} (names say what a level is; "
            f"known: {', '.join(ES_LEVEL_NAMES)})" for old, new in FORMER_LEVEL_NAMES.items()},
}


def check_level_name(name: str) -> str:
    """``name`` if it is an electrostatics preset, else ValueError saying which names are known."""
    if name in RETIRED_LEVEL_NAMES:
        raise ValueError(RETIRED_LEVEL_NAMES[name])
    if name not in ES_LEVEL_NAMES and name not in SURFACE_LEVEL_NAMES:
        raise ValueError(f"unknown electrostatics level {name!r}; known: {', '.join(ES_LEVEL_NAMES + SURFACE_LEVEL_NAMES)}")
    return name


class Discretisation(Frozen):
    """Resolution of the mechanics and electrostatics solves.

    ``level`` picks the mechanics preset (see
    :func:`cfsgen.solvers.mechanics.mesh.mechanics_cells`); the explicit cell counts,
    when given, override it.  ``electrostatics_level`` names the
    capacitance solver's preset (:data:`ES_LEVEL_NAMES`, defined in
    :mod:`cfsgen.solvers.electrostatics.levels`).  Both defaults are our
    choice: ``level`` 0 here (the arm scene sets 2, the cheapest mesh within
    0.5 % of the finest level on every recorded output), ``h20-sparse-coarsened`` the fastest
    electrostatics level within the raw-readout target once absolute readouts
    are anchored to the open-space rest value.  The measurements behind both
    are in BENCHMARKS.md, "Mechanics" and "Run time against error".
    ``rest_anchor`` says where the absolute readouts' rest value comes from
    (the calibrated readouts are the FEM's own in either case).
    """

    level: int = Field(0, ge=0, le=5)
    electrostatics_level: str = Field("h20-sparse-coarsened", description="electrostatics preset: " + ", ".join(ES_LEVEL_NAMES + SURFACE_LEVEL_NAMES))
    # upper bounds (our choice): twice the finest preset's (SOLID_LEVELS[5] = 6 x 60, WALL_LEVELS[5] = 8);
    # beyond them a mesh only fails on memory, after the work has started
    cells_xy: int | None = Field(None, ge=1, le=12)
    cells_z: int | None = Field(None, ge=1, le=120)
    # Chamber bodies only.  Upper bound (our choice): 2^-6 of the in-plane size
    # is already below a tenth of the wall's cells at every preset.
    corner_grading: int = Field(
        0,
        ge=0,
        le=6,
        description="chamber bodies: geometric cells (ratio 2) by which the in-plane size halves towards "
        "each inner edge of the chamber, where the walls meet (0: uniform)",
    )
    quadrature_order: int = Field(5, ge=3, le=9, description="exact polynomial degree")
    # Our choice, measured: see BENCHMARKS.md ("Actuator mechanics: selective
    # reduced integration").  Only laws with an isochoric/volumetric split (Ogden) are
    # affected; SVK and neo-Hookean are always integrated at quadrature_order.
    selective_reduced_integration: bool = Field(
        True,
        strict=True,
        description="integrate the volumetric energy bulk/2 (J-1)^2 of split laws at 2x2x2 Gauss "
        "(the rest at quadrature_order): removes volumetric locking of nearly incompressible laws",
    )
    # Our choice, measured (cfs-bench reference, cfs-bench surface; BENCHMARKS.md): at rest both
    # solvers converge at first order at the levels a frame can afford (the air grid 2-13 % high,
    # the surface level 0.6-1.0 % low), their relative changes much faster.  The arm sets
    # "extrapolated" (its surface default), the actuator keeps "bem" (its air-grid default).
    rest_anchor: Literal["bem", "extrapolated", "none"] = Field(
        "bem",
        description="absolute readouts C = C_rest,anchor * C_h / C_h,rest (the solver's relative change on an "
        "open-space rest value): 'bem' the flat-panel boundary elements' rest value, 'extrapolated' the "
        "surface boundary elements' own rest readouts extrapolated to zero panel size from three "
        "refinements; 'none' reports the solver's own C_h",
    )

    @field_validator("electrostatics_level")
    @classmethod
    def _known_level(cls, v: str) -> str:
        return check_level_name(v)

# ------------------------------------------------------------------------ scene
class Scene(Frozen):
    """One robot with its sensor array: geometry, material, electrodes, loads."""

    # a path component of every output (OUT/<name>/..., cfs-sim's <name>-<family>.nc)
    name: str = Field(..., pattern=r"^[A-Za-z0-9_.-]+$", description="letters, digits, '_', '.', '-'")
    geometry: Geometry
    material: Material
    electrodes: tuple[Electrode, ...]
    layers: tuple[tuple[int, ...], ...] = Field(
        ..., description="1-based electrode numbers of each layer, in readout order"
    )
    families: tuple[str, ...] = Field(..., description="episode families this scene supports")
    discretisation: Discretisation = Discretisation()
    gravity: bool = False

    @field_validator("name")
    @classmethod
    def _not_dots(cls, v: str) -> str:
        if v in (".", ".."):
            raise ValueError(f"{v!r} is not a usable folder name")
        return v

    @field_validator("families")
    @classmethod
    def _known_families(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        for f in v:
            if f not in FAMILIES:
                raise ValueError(f"unknown family {f!r}; known: {sorted(FAMILIES)}")
        return v

    @field_validator("layers")
    @classmethod
    def _layers_read_out(cls, v: tuple[tuple[int, ...], ...]) -> tuple[tuple[int, ...], ...]:
        for k, layer in enumerate(v):
            if len(layer) < 2:
                raise ValueError(f"layers[{k}] has {len(layer)} electrode(s); a layer needs at least 2 to give a readout")
        return v

    @model_validator(mode="after")
    def _electrodes_on_faces(self) -> "Scene":
        if "inflation" in self.families and self.geometry.chamber is None and self.geometry.mesh is None:
            raise ValueError("families: 'inflation' needs geometry.chamber (a closed chamber to pressurise), or a "
                             "geometry.mesh file with a 'chamber' group")
        if self.discretisation.corner_grading and self.geometry.mesh is not None:
            raise ValueError("discretisation.corner_grading: grades the built-in box mesh towards its chamber's edges; "
                             "a body from geometry.mesh is meshed as its file says (grade the file's mesh instead, "
                             "and set corner_grading = 0)")
        if self.discretisation.corner_grading and self.geometry.chamber is None:
            raise ValueError("discretisation.corner_grading: grades towards a chamber's edges, and geometry.chamber is not set")
        if self.electrodes and not self.layers:
            raise ValueError("layers: the scene has electrodes but no layer, so no readouts")
        from_file = self.geometry.mesh is not None
        if from_file and self.electrodes:
            raise ValueError("electrodes: a body from a mesh file takes its electrodes from the file's "
                             "electrode_<n> groups; set electrodes = []")
        n_round = None if self.geometry.cylinder is None else len(self.geometry.cylinder.electrodes)
        if n_round is not None and self.electrodes:
            raise ValueError("electrodes: a cylinder body's electrodes are geometry.cylinder.electrodes; set electrodes = []")
        lo, hi = self.geometry.body.lo, self.geometry.body.hi
        tol = 1e-12
        for n, (e, place) in enumerate(zip(self.electrodes, self.electrode_placements())):
            if e.s[0] < lo[place.s_axis] - tol or e.s[1] > hi[place.s_axis] + tol:
                raise ValueError(f"electrodes[{n}].s = {e.s} lies off its face {e.face}")
            if e.z[0] < lo[2] - tol or e.z[1] > hi[2] + tol:
                raise ValueError(f"electrodes[{n}].z = {e.z} lies off its face {e.face}")
            for m in range(n):
                o = self.electrodes[m]
                if o.face == e.face and _overlap(o.s, e.s) and _overlap(o.z, e.z):
                    raise ValueError(f"electrodes[{n}] overlaps electrodes[{m}] on face {e.face}")
        seen: set[int] = set()
        for k, layer in enumerate(self.layers):
            for e in layer:
                n_have = len(self.electrodes) if n_round is None else n_round
                if not 1 <= e <= n_have and not (from_file and e >= 1):  # a file's: checked on reading it
                    raise ValueError(f"layers[{k}] names electrode {e}, which does not exist")
                if e in seen:
                    raise ValueError(f"layers[{k}]: electrode {e} is in more than one layer")
                seen.add(e)
        return self

    def electrode_placements(self) -> tuple[ElectrodePlacement, ...]:
        """Where each electrode lies on the body at rest, in electrode order (:class:`ElectrodePlacement`).

        ``+x``/``-x`` faces are the planes x = hi[0] / lo[0] with ``s`` along y; ``+y``/``-y`` the
        planes y = hi[1] / lo[1] with ``s`` along x; ``z`` is always along the body.
        """
        lo, hi = self.geometry.body.lo, self.geometry.body.hi
        out = []
        for e in self.electrodes:
            normal_axis = 0 if e.face[1] == "x" else 1
            sign = 1 if e.face[0] == "+" else -1
            plane = hi[normal_axis] if sign > 0 else lo[normal_axis]
            out.append(ElectrodePlacement(normal_axis, sign, plane, 1 - normal_axis, e.s, e.z))
        return tuple(out)

    def readout_pairs(self) -> list[tuple[int, int, int]]:
        """(layer, i, j) for every readout, 1-based, layer-major, pairs (1,2) (1,3) ... ."""
        out = []
        for k, layer in enumerate(self.layers, start=1):
            for a in range(len(layer)):
                for b in range(a + 1, len(layer)):
                    out.append((k, layer[a], layer[b]))
        return out


def describe_mechanics(level: int, corner_grading: int = 0) -> str:
    """How summaries name a mechanics mesh: ``"level 0"``, or with its grading towards a chamber's edges."""
    graded = f" graded towards the chamber's edges in {corner_grading} halvings" if corner_grading else ""
    return f"level {level}{graded}"


def _overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return min(a[1], b[1]) - max(a[0], b[0]) > 1e-12


def config_hash(model: BaseModel) -> str:
    """Stable short digest of a config (sorted JSON of its fields)."""
    blob = json.dumps(model.model_dump(mode="json"), sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def validate_scene(data: dict, source: str = "config") -> Scene:
    """Build a :class:`Scene` from plain data or raise :class:`ConfigError`."""
    try:
        return Scene.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, source)) from None
