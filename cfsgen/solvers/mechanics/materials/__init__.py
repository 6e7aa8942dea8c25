"""Hyperelastic constitutive laws as pure point kernels.

Convention (shared by every law):

* numba point kernel ``law(F, params, S, D, tangent) -> W``: ``F`` is the
  deformation gradient (3, 3); the kernel writes the second Piola-Kirchhoff
  stress ``S`` (3, 3), Pa, and, if ``tangent``, the material tangent
  ``D = dS/dE`` (3, 3, 3, 3), Pa, in place (else ``D`` is left as it was: a
  residual alone does not pay for the tangent, most of a point's work in the
  Ogden law) and returns the strain energy density ``W``, J/m^3.  ``params``
  is a float64 vector whose layout each law documents.
* numpy twin ``law_numpy(F, params) -> (W, S, D)`` with ``F`` of shape
  (..., 3, 3), returning arrays with the same leading axes; used by tests to
  check the numba kernel, never in hot loops.

:func:`material_law` maps a config model to (kernel, numpy twin, params).
:func:`volumetric_split` gives, for a law of the form
W = W_iso(isochoric stretches) + bulk/2 (J - 1)^2, its two parts as separate
laws (for selective reduced integration), or None for a law without that split.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

from cfsgen.config import SVK, NeoHookean, Ogden

from . import neohooke, ogden, svk, volumetric

__all__ = ["PointLaw", "material_law", "volumetric_split"]


class PointLaw(NamedTuple):
    """A numba point kernel, its numpy twin and its params vector (unpacks as a 3-tuple)."""

    kernel: Callable
    numpy: Callable
    params: np.ndarray


def material_law(material: SVK | NeoHookean | Ogden) -> PointLaw:
    """(numba point kernel, numpy twin, params vector) of a material config."""
    if isinstance(material, SVK):
        lam, mu = material.lame
        return PointLaw(svk.svk, svk.svk_numpy, np.array([lam, mu]))
    if isinstance(material, NeoHookean):
        lam, mu = material.lame
        return PointLaw(neohooke.neohooke, neohooke.neohooke_numpy, np.array([lam, mu]))
    if isinstance(material, Ogden):
        return PointLaw(ogden.ogden, ogden.ogden_numpy, ogden.pack_params(material))
    raise TypeError(f"no constitutive law for {type(material).__name__}")


def volumetric_split(material: SVK | NeoHookean | Ogden) -> tuple[PointLaw, PointLaw] | None:
    """(isochoric law, volumetric law) whose sum is ``material``'s law, or None.

    Only the Ogden law has the split W = W_iso(J^(-1/3) lambda_i) + bulk/2 (J - 1)^2:
    its isochoric part is the same kernel with bulk = 0, its volumetric part
    :func:`volumetric.volumetric` with params [bulk].  The two others have none:
    SVK's lambda/2 tr(E)^2 + mu tr(E^2) mixes volume and shape change in both
    terms, and the compressible neo-Hookean mu/2 (tr C - 3) - mu ln J +
    lambda/2 (ln J)^2 is not isochoric in its mu part (-mu ln J, and tr C
    itself changes with J), so neither has an isochoric part to keep at the full
    rule.
    """
    if isinstance(material, Ogden):
        params = ogden.pack_params(material)
        iso = params.copy()
        iso[0] = 0.0  # bulk = 0 leaves exactly the isochoric sum of the Ogden terms
        return (
            PointLaw(ogden.ogden, ogden.ogden_numpy, iso),
            PointLaw(volumetric.volumetric, volumetric.volumetric_numpy, np.array([material.bulk])),
        )
    return None
