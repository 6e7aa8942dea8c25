"""The class-by-class surface solve (:mod:`cfsgen.solvers.bem.surface.classwise`) against the dense one.

Tolerances:

* In double precision the class matrices are the dense solve's, added in row blocks instead of whole
  blocks (the same sums, bit for bit, :func:`test_class_matrices_are_the_dense_blocks_combined`), and
  GMRES stops at a residual of 1e-10 of the right-hand side: the Maxwell matrix agrees with the LU
  solution to about that (measured 6e-14 to 4e-13 of the largest |K| on the actuator with 0.25 mm
  electrode edges); asserted 1e-9.
* In single precision each entry is rounded to 6e-8 of itself; the readouts moved by 7e-9 to 2e-8 of
  themselves there (and on the slab below); asserted 1e-6, two orders above what was seen and three
  below any discretisation error of these solvers.
"""

import numpy as np
import pytest

from cfsgen.solvers.bem.surface import SurfaceSettings, SurfaceSystem
from cfsgen.solvers.bem.surface.classwise import (
    block_jacobi,
    class_system,
    solve_classwise,
)
from cfsgen.solvers.bem.surface.kernels import assemble_rows, product_rows
from cfsgen.solvers.bem.surface.mirror import group
from cfsgen.solvers.bem.surface.patches import box_patches

ST = SurfaceSettings(h_max=0.5, h_edge=0.05, h_body=0.2)


def _slab():
    """Slab 1 x 1 x 0.3 m (eps_r 3) with electrodes 0 and 1 mirror images in x = 1/2, electrode 2 its own."""
    p = box_patches((0, 0, 0), (1, 1, 0.3), 1, eps_behind=3.0, eps_front=1.0, electrode=None)
    p.electrodes[5] = [(0, 0.1, 0.4, 0.2, 0.8), (1, 0.6, 0.9, 0.2, 0.8), (2, 0.1, 0.9, 0.85, 0.95)]
    return p


@pytest.fixture(scope="module")
def slab():
    return SurfaceSystem(_slab(), ST)


def _bent(system, symmetric: bool):
    X = system.patches.nodes
    nodes = X.copy()
    nodes[..., 2] += 0.3 * ((X[..., 0] - 0.5) ** 2 if symmetric else X[..., 0] ** 2)
    return nodes


def test_product_rows_against_numpy():
    rng = np.random.default_rng(1)
    M = rng.normal(size=(37, 23))
    X = rng.normal(size=(23, 3))
    out = np.empty((37, 3))
    for dtype in (np.float64, np.float32):
        Md = M.astype(dtype)
        product_rows(Md, X, 0, 37, out)
        assert np.allclose(out, Md.astype(np.float64) @ X, rtol=1e-14, atol=1e-14)


def test_class_matrices_are_the_dense_blocks_combined(slab):
    """Assembled in row blocks of 7 and summed per class, the matrices are the dense solve's class matrices."""
    _, half = slab._half(slab.patches.nodes)
    G = group(slab.mirrors, slab._ref_geometry["centre"])
    g = half._ref_geometry
    nf = len(half)
    args = list(half.assembly_args(g, system=True))
    A = np.empty((G.order, nf, nf))
    D = np.empty((G.order, int((half.panels.electrode >= 0).sum()), nf))
    for k in range(G.order):
        args[0] = G.apply(k, g["centre"])
        args[1] = G.apply(k, g["normal"], vector=True)
        args[28] = k == 0
        assemble_rows(*args, 0, nf, A[k], D[k])
    for c in range(G.order):
        M, Dc = class_system(half, G, g, c, np.float64, rows=7)
        assert np.array_equal(M, np.einsum("g,gij->ij", G.chi[c], A))
        assert np.array_equal(Dc, np.einsum("g,gij->ij", G.chi[c], D))


@pytest.mark.parametrize("symmetric", [True, False], ids=["mirrored", "full system"])
def test_classwise_readouts_are_the_dense_ones(slab, symmetric):
    nodes = _bent(slab, symmetric)
    dense = slab.solve(nodes)
    scale = np.abs(dense.K).max()
    double = solve_classwise(slab, nodes, dtype=np.float64, block=40)
    single = solve_classwise(slab, nodes, dtype=np.float32, block=40)
    assert double.mirrors == dense.mirrors == (1 if symmetric else 0)
    assert np.abs(double.K - dense.K).max() <= 1e-9 * scale
    assert np.abs(single.K - dense.K).max() <= 1e-6 * scale
    assert double.iterations > 0
    assert np.allclose(double.charge, dense.charge, rtol=0, atol=1e-9 * np.abs(dense.charge).max())


def test_block_jacobi_inverts_whole_patch_blocks():
    """Blocks end at the first patch change at least ``block`` rows on; a tail under half a block joins
    the one before it."""
    rng = np.random.default_rng(2)
    patch = np.repeat(np.arange(6), [3, 4, 2, 5, 1, 3])  # 18 rows, patch changes at 3, 7, 9, 14, 15
    M = rng.normal(size=(18, 18)) + 10 * np.eye(18)
    r = rng.normal(size=18)
    for block, blocks in ((5, ((0, 7), (7, 14), (14, 18))), (9, ((0, 9), (9, 18))), (10, ((0, 18),))):
        z = block_jacobi(M, patch, block=block) @ r
        for a, b in blocks:
            assert np.allclose(M[a:b, a:b] @ z[a:b], r[a:b], rtol=0, atol=1e-12)
