"""Per-law specialisations of :func:`cfsgen.solvers.mechanics.kernels.element_forces`, cached on disk.

Each specialisation is the cell-range kernel
:func:`~cfsgen.solvers.mechanics.kernels.element_forces_cells` with one law fixed;
:func:`element_forces_for` runs it over all cells in parallel.
``element_forces_cells`` takes the material's point kernel as an argument, which
numba cannot cache across processes (the cache index would pickle the
dispatcher type, and fails once two processes used different laws).  Each
function here fixes one law as a global instead, so its cache key holds only
arrays and flags: a new process (a CLI call, a pipeline worker) loads the
compiled code instead of compiling it again (seconds per law).  numba's
cache is keyed by this file, not by ``kernels.py`` whose code these
specialisations inline: a change to the cell kernel there must come with a
change here (this sentence came with the blocked tangent of issue 29, and again with the tetrahedra's node count of issue 30), or a
process would load the old compiled code.  The same holds for the point laws they inline (the Ogden law's own
3 x 3 eigensolver came with this sentence).

The four wrappers are written out on purpose: functions made by a factory
would share one source location and qualified name, which is what numba's
disk cache is keyed by, and closures over a dispatcher are not cacheable.

:func:`element_forces_for` returns the specialisation of a law kernel, or
``None`` for a kernel without one (the caller then uses the generic kernel).
"""

from __future__ import annotations

from numba import njit

from cfsgen.solvers.mechanics.kernels import element_forces_cells, run_element_forces
from cfsgen.solvers.mechanics.materials import neohooke, ogden, svk, volumetric

__all__ = ["element_forces_for"]


@njit(nogil=True, error_model="numpy", cache=True)
def element_forces_svk(u, conn, dNdX, w, params, want_tangent, first, stop, re, Ke, energy, min_J):
    element_forces_cells(u, conn, dNdX, w, svk.svk, params, want_tangent, first, stop, re, Ke, energy, min_J)


@njit(nogil=True, error_model="numpy", cache=True)
def element_forces_neohooke(u, conn, dNdX, w, params, want_tangent, first, stop, re, Ke, energy, min_J):
    element_forces_cells(u, conn, dNdX, w, neohooke.neohooke, params, want_tangent, first, stop, re, Ke, energy, min_J)


@njit(nogil=True, error_model="numpy", cache=True)
def element_forces_ogden(u, conn, dNdX, w, params, want_tangent, first, stop, re, Ke, energy, min_J):
    element_forces_cells(u, conn, dNdX, w, ogden.ogden, params, want_tangent, first, stop, re, Ke, energy, min_J)


@njit(nogil=True, error_model="numpy", cache=True)
def element_forces_volumetric(u, conn, dNdX, w, params, want_tangent, first, stop, re, Ke, energy, min_J):
    element_forces_cells(u, conn, dNdX, w, volumetric.volumetric, params, want_tangent, first, stop, re, Ke, energy, min_J)


_SPECIALISED = {
    svk.svk: element_forces_svk,
    neohooke.neohooke: element_forces_neohooke,
    ogden.ogden: element_forces_ogden,
    volumetric.volumetric: element_forces_volumetric,
}


def element_forces_for(law):
    """:func:`~cfsgen.solvers.mechanics.kernels.element_forces` with ``law`` fixed, through its disk-cached
    specialisation (same arguments without ``law``), or ``None`` if ``law`` has no specialisation."""
    cells = _SPECIALISED.get(law)
    if cells is None:
        return None

    def element_forces(u, conn, dNdX, w, params, want_tangent):
        return run_element_forces(cells, (u, conn, dNdX, w, params, want_tangent), conn.shape, want_tangent)

    return element_forces
