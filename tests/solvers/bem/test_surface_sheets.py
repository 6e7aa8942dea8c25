"""Panels bounded by the gap to the nearest other sheet of the surface (``SurfaceSettings.h_sheet``).

A thin wall's two faces carry charges a wall thickness apart; the sheet gap
(:func:`sheet_gap`) is that thickness, through the silicone or across air,
and ``h_sheet`` bounds every panel by a multiple of it.  Known answers: a slab's
two large faces are its thickness apart, a hollow box's walls their thickness,
and the gap of a body is unchanged by a rigid motion.
"""

import numpy as np
import pytest

from cfsgen.solvers.bem.surface import SurfaceSettings
from cfsgen.solvers.bem.surface.patches import Patches, box_patches, sheet_gap
from cfsgen.solvers.bem.surface.solve import SurfaceSystem


def _centres(p: Patches) -> np.ndarray:
    return p.nodes[:, 4]


def test_slab_faces_are_its_thickness_apart():
    t = 0.1
    p = box_patches((0, 0, 0), (1, 1, t), 4, electrode=None)
    g = sheet_gap(p, reach=0.5)
    z = _centres(p)[:, 2]
    big = (np.abs(z) < 1e-12) | (np.abs(z - t) < 1e-12)  # the two 1 x 1 faces
    np.testing.assert_allclose(g[big], t, rtol=1e-12)
    # the thin side faces: their other sheet (the opposite side, 1 m away) is beyond the reach, and
    # the big faces they meet at a fold are not across them (normals 90 deg apart)
    assert np.all(np.isinf(g[~big]))


def test_hollow_box_walls_and_chamber():
    """A box with a box-shaped chamber (walls 0.05 thick, the chamber 0.3 across in z): each face's
    nearest other sheet is its wall's other face; with a reach short of the wall, none."""
    outer = box_patches((0, 0, 0), (1, 1, 0.4), 4, eps_behind=3.0, electrode=None)
    inner = box_patches((0.05, 0.05, 0.05), (0.95, 0.95, 0.35), 4, eps_behind=3.0, electrode=None)
    p = Patches(np.concatenate([outer.nodes, inner.nodes]), np.r_[outer.eps_behind, inner.eps_behind],
                np.r_[outer.eps_front, inner.eps_front])
    g = sheet_gap(p, reach=0.25)
    np.testing.assert_allclose(g, 0.05, rtol=1e-12)
    assert np.all(np.isinf(sheet_gap(p, reach=0.04)))
    # across the chamber (0.3 between its floor and ceiling) once the wall is not nearer: the inner
    # box alone
    gi = sheet_gap(inner, reach=0.5)
    z = _centres(inner)[:, 2]
    floor_ceiling = (np.abs(z - 0.05) < 1e-12) | (np.abs(z - 0.35) < 1e-12)
    np.testing.assert_allclose(gi[floor_ceiling], 0.3, rtol=1e-12)


def test_gap_invariant_under_rigid_motion():
    p = box_patches((0, 0, 0), (1, 0.8, 0.1), 3, electrode=None)
    a = np.radians(37.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) @ \
        np.array([[1, 0, 0], [0, np.cos(2 * a), -np.sin(2 * a)], [0, np.sin(2 * a), np.cos(2 * a)]])
    q = Patches(p.nodes @ R.T + np.array([0.3, -2.0, 5.0]), p.eps_behind, p.eps_front)
    np.testing.assert_allclose(sheet_gap(q, 0.5), sheet_gap(p, 0.5), rtol=1e-12)


@pytest.mark.parametrize("h_sheet", [2.0, 1.0])
def test_panels_no_wider_than_h_sheet_gaps(h_sheet):
    t = 0.1
    p = box_patches((0, 0, 0), (1, 1, t), 2, electrode=None)
    off = SurfaceSystem(p, SurfaceSettings(h_max=0.5, h_edge=10, h_body=10, h_sheet=None))
    on = SurfaceSystem(p, SurfaceSettings(h_max=0.5, h_edge=10, h_body=10, h_sheet=h_sheet))
    L = p.lengths()[on.panels.patch]
    sides = (on.panels.box[:, [1, 3]] - on.panels.box[:, [0, 2]]) * L
    gap = sheet_gap(p, 0.5 / h_sheet)[on.panels.patch]
    bound = np.minimum(0.5, h_sheet * gap)
    assert np.all(sides <= bound[:, None] * (1 + 1e-9))
    assert len(on) > len(off)  # the bound binds on the big faces (0.5 m patches, 0.1 m apart)
    # the key changes with the setting; off (None), it is left out of the key (the keys of the
    # settings from before the setting existed)
    assert SurfaceSettings(h_sheet=h_sheet).key() != SurfaceSettings(h_sheet=1.5 * h_sheet).key()
    assert SurfaceSettings(h_sheet=None).key() != SurfaceSettings(h_sheet=h_sheet).key()
    assert "h_sheet" not in repr(SurfaceSettings(h_sheet=None).key())
    assert SurfaceSettings(h_sheet=h_sheet).refined(1).h_sheet == h_sheet / 2
