"""Numba element kernels for P1/P2 growth mechanics and their scatter into a fixed CSR pattern.

Local element dof order: 3·a + i (node a = 0..3 or 0..9 in scikit-fem's ElementTetP1/P2 order,
component i = 0..2). Global vector dof: 3·s + i with s the scalar dof of scikit-fem's basis.
Units: lengths mm, stresses MPa, residual entries N (MPa·mm²).
"""

from __future__ import annotations

import functools
from pathlib import Path
from types import ModuleType

import numba
import numpy as np
import scipy.sparse as sps

from netdsl.codegen import cache
from netdsl.mechanics import laws, material


_TEMPLATE = Path(__file__).with_name("_kernels_src.py")


def kernels(law: laws.Law | None = None) -> ModuleType:
    """Compiled kernels (module) of one strain energy (default: neo-Hookean): element_kernel,
    growth_fill, stress_fill, coupling_fill and the mixed formulation's volumetric_kernel.

    The template ``_kernels_src.py`` bound to the generated law module (``material.law_module``)
    and loaded through the code cache; the law module's name is in the text, so any change to
    the law or the template is a new file.
    """
    return _kernels(material.law_module(law))


@functools.lru_cache(maxsize=None)
def _kernels(law_module: ModuleType) -> ModuleType:
    source = cache.bind(_TEMPLATE, law_module, material.LAW_FUNCTIONS)
    return cache.load_module(source, "netdsl_skfem_kernels")


@numba.njit(cache=True)
def _scatter_blocks(b, off, e0, nptr, free, values, data):
    """data += block values [nc, 3m, 3m] of blocks e0 .. e0 + nc of b [nb, m] (scalar nodes),
    entry (3a+i, 3c+k) at 9·nptr[s] + 3·m_s·i + 3·off[e, a, c] + k (s = b[e, a], m_s its
    row's neighbours; `CsrPattern.indices`); constrained rows and columns (free False) are
    skipped. Blocks in order, entries in row-major order within a block."""
    nc, m = values.shape[0], b.shape[1]
    for e in range(nc):
        for a in range(m):
            s = b[e0 + e, a]
            count = nptr[s + 1] - nptr[s]
            for i in range(3):
                if not free[3 * s + i]:
                    continue
                for c in range(m):
                    t = b[e0 + e, c]
                    base = 9 * nptr[s] + 3 * count * i + 3 * off[e0 + e, a, c]
                    for k in range(3):
                        if free[3 * t + k]:
                            data[base + k] += values[e, 3 * a + i, 3 * c + k]


@numba.njit(cache=True)
def _fill_indices(nptr, cols, out):
    """`CsrPattern.indices`: node row s's j-th neighbour t = cols[nptr[s] + j] gives, in dof
    row 3s+i, the columns 3t+k at 9·nptr[s] + 3·m_s·i + 3j + k (m_s = the row's neighbours)."""
    for s in range(nptr.size - 1):
        m = nptr[s + 1] - nptr[s]
        for j in range(m):
            t = cols[nptr[s] + j]
            for i in range(3):
                base = 9 * nptr[s] + 3 * m * i + 3 * j
                for k in range(3):
                    out[base + k] = 3 * t + k


class CsrPattern:
    """Fixed CSR pattern of the 3N x 3N vector matrix, built from the scalar-node pattern.

    `blocks` is a list of int arrays [nb, m] of scalar nodes; block values are [nb, 3m, 3m] with
    local dof 3·a + i. The first block list (elements) must contain every node pair of the
    others. Rows/columns of `constrained` dofs keep only a unit diagonal (homogeneous Dirichlet by
    row-and-column elimination; keeps the matrix symmetric and its 3x3 nodal block structure).
    Within a node row, dof row 3s+i lists the columns 3t+k of its neighbours t in order.
    A matrix is summed block list by block list, in chunks of blocks: `zeros`, `add`, `matrix`;
    per block the pattern keeps the place of each node pair in its row (int32, m² per block).
    """

    def __init__(self, nnodes: int, blocks: list[np.ndarray], constrained: np.ndarray):
        self.ndof = ndof = 3 * nnodes
        e = blocks[0].astype(np.int64)
        keys = np.sort((e[:, :, None] * nnodes + e[:, None, :]).ravel())
        self._keys = keys = keys[np.concatenate([[True], keys[1:] != keys[:-1]])]
        rows = keys // nnodes
        self._nptr = np.zeros(nnodes + 1, np.int64)
        np.cumsum(np.bincount(rows, minlength=nnodes), out=self._nptr[1:])
        self._m = np.diff(self._nptr)
        self.nnz = 9 * keys.size
        start = 9 * self._nptr[:-1, None] + 3 * self._m[:, None] * np.arange(3)    # [N, 3]
        self.indptr = np.append(start.ravel(), self.nnz).astype(np.int32)
        self.indices = np.empty(self.nnz, np.int32)
        _fill_indices(self._nptr, keys % nnodes, self.indices)
        self._free = np.ones(ndof, bool)
        self._free[constrained] = False
        self._blocks = [(np.asarray(b), self._offsets(np.asarray(b, np.int64), nnodes))
                        for b in blocks]
        cons = np.asarray(constrained, np.int64)
        self._diag_constrained = self._positions(cons // 3, cons % 3, cons // 3, cons % 3,
                                                 nnodes)

    def _positions(self, s, i, t, k, nnodes):
        q = np.searchsorted(self._keys, s * nnodes + t)
        return 9 * self._nptr[s] + 3 * self._m[s] * i + 3 * (q - self._nptr[s]) + k

    def _offsets(self, b, nnodes):
        """off [nb, m, m] (int32): the place of node b[e, c] among node b[e, a]'s neighbours."""
        off = np.empty(b.shape + (b.shape[1],), np.int32)
        for start in range(0, b.shape[0], 1 << 16):
            c = b[start:start + (1 << 16)]
            q = np.searchsorted(self._keys, c[:, :, None] * nnodes + c[:, None, :])
            off[start:start + len(c)] = q - self._nptr[c][:, :, None]
        return off

    def zeros(self) -> np.ndarray:
        """A data array [nnz] to sum blocks into."""
        return np.zeros(self.nnz)

    def add(self, data: np.ndarray, which: int, values: np.ndarray, start: int = 0) -> None:
        """data += block values [nc, 3m, 3m] of blocks start .. start + nc of block list
        `which`."""
        b, off = self._blocks[which]
        _scatter_blocks(b, off, start, self._nptr, self._free, values, data)

    def matrix(self, data: np.ndarray) -> sps.csr_matrix:
        """The CSR matrix of summed `data` (taken over), with the constrained diagonal set."""
        data[self._diag_constrained] = 1.0
        return sps.csr_matrix((data, self.indices, self.indptr), shape=(self.ndof, self.ndof))
