"""Linear algebra of the structured QP: sparse kernels, the Newton matrix, its Cholesky factor, BLAS threads.

Both methods of :class:`.structured.StructuredQP` spend their time in two kinds of kernel:

* products with the sparse constraint matrix G and its transpose (:class:`SparseOp`: G in
  CSR, G' the same arrays read as CSC, scipy's compiled kernels called directly);
* dense Cholesky factorisations (LAPACK ``dpotrf`` / ``dpotrs``) of small positive-definite
  matrices, with OpenBLAS limited to one thread by default (:class:`BlasThreads`): on a
  shared 2-core machine OpenBLAS threads that wait for each other make them ten times slower.

Newton matrix of the interior point (:class:`NewtonMatrixMixin`)
-----------------------------------------------------------------
Each step solves the reduced positive-definite system

    (P + G' W^-2 G) dw = r1 + G' W^-2 r2,      dz = W^-2 (G dw - r2)

(see :mod:`.interior_point`). Its matrix (nx x nx, nx = 3 N H') is block-diagonal per drone
for the cost, the cones and the box rows: with ``Tall`` the condensed rows T_i of one drone
(:mod:`.assembly`) and B_i the scaled 3 x 3 block of W^-2 of row i (``(I + 2 w1 w1') / eta^2``
divided by the cone bound t^2 for a SOC, the orthant weights z/s of the two box rows on the
diagonal),

    K_kk = P_blk + sum_i sum_{a<=b} B_i[a, b] kron(T_i'T_i, E_ab + E_ba [a<b]),

one matrix product of the (N, 6 nrow) weights against a basis ``Qd`` built once. Each
separation pair (k, l) adds the coupling ``K_kl = sum_h d_h g_h g_h'`` (g_h = Tp_h (x) n_h,
d_h = z/s of its row) to the (k, k) and (l, l) blocks and subtracts it in (k, l); a one-drone
(obstacle) row adds to its drone's block only. Only the upper triangle of the coupling blocks
is written, which is all ``dpotrf`` reads; one factorisation serves the three right-hand
sides of an iteration. If it fails, the diagonal is shifted by ``1e-10`` relatively plus
``1e-12`` and it is tried once more.

Three factorisations of the same matrix, chosen by its structure (:meth:`NewtonMatrixMixin._factor`):

* no coupling rows (every separation row is a one-drone row: the braking subset against fixed
  drones, or the distributed back-end against the neighbours' last plans) and more than
  ``BLOCK_MIN_VARS`` variables: the matrix is block-diagonal, N Cholesky factors of 3H' x 3H'
  (:class:`BlockCholesky`), linear in N;
* coupling rows and more than ``SPARSE_MIN_VARS`` variables: a supernodal sparse Cholesky
  (CHOLMOD, :class:`SparseCholesky`) of the block-sparse matrix, whose blocks are the drones and
  the kept pairs (a few per drone at any density), assembled without the dense matrix;
* otherwise dense ``dpotrf`` (:class:`DenseCholesky`), fastest for a few hundred variables.

Schur complement of the active-set method (:func:`schur_blocks`)
----------------------------------------------------------------
``S = A H^-1 A'`` for active gradients A (na, nx) and H^-1 block-diagonal per drone; each row
of A touches one or two drones, so S is summed per drone over the rows that touch it instead
of formed densely (na^2 n b flops), and factored dense. Above ``SPARSE_SCHUR_MIN_ROWS`` active rows
or ``SPARSE_SCHUR_MIN_VARS`` variables (a hundred drones and more) A and S stay sparse
(:func:`sparse_schur_solve`): two rows couple in S only through a drone they share, so S has the
sparsity of the pair graph and CHOLMOD factors it in time about linear in the rows, where the dense
factor grows as na^3.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os

import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dpotrf, dpotrs

try:                                                           # scipy's compiled sparse kernels (see SparseOp)
    from scipy.sparse import _sparsetools as _st
except ImportError:                                            # pragma: no cover
    _st = None

__all__ = ['SparseOp', 'BlasThreads', 'NewtonMatrixMixin', 'schur_blocks', 'inf_norm', 'DIAG6', 'SYM_A', 'SYM_B',
           'DenseCholesky', 'BlockCholesky', 'SparseCholesky', 'BLOCK_MIN_VARS', 'SPARSE_MIN_VARS',
           'SPARSE_SCHUR_MIN_ROWS', 'SPARSE_SCHUR_MIN_VARS', 'dense_schur_solve', 'sparse_schur_solve']

BLOCK_MIN_VARS = 240
"""A Newton matrix without coupling is factored per drone block beyond this many variables (nx)."""

SPARSE_MIN_VARS = 600
"""A coupled Newton matrix is factored sparsely (CHOLMOD) beyond this many variables (nx = 3 N H'): measured
on the N = 100 matrix (nx 1500, 5 % dense) 7 ms instead of 40-400 ms for dense ``dpotrf``."""


class DenseCholesky:
    """A dense Cholesky factor (LAPACK, lower): ``solve(b)`` for b (nx,) or (nx, k)."""

    def __init__(self, c):
        self.c = c

    def solve(self, b):
        """X with M x = b."""
        return dpotrs(self.c, b, lower=1)[0]


class BlockCholesky:
    """Cholesky factors L_k (n, b, b) of a block-diagonal matrix: ``solve(b)`` for b (n b,) or (n b, k)."""

    def __init__(self, factors):
        self.L = factors

    def solve(self, rhs):
        """X with M x = b: two batched triangular solves per block."""
        n, b, _ = self.L.shape
        shape = rhs.shape
        y = np.asarray(rhs, float).reshape(n, b, -1)
        y = np.linalg.solve(self.L, y)
        y = np.linalg.solve(self.L.transpose(0, 2, 1), y)
        return y.reshape(shape)


class SparseCholesky:
    """CHOLMOD's supernodal factor of a sparse positive-definite matrix (cvxopt): ``solve(b)`` for b (nx,) or (nx, k).

    ``symbolic`` (the analysis and fill-reducing ordering of the pattern) is reused while the
    pattern stays (the pairs of one solve), so each interior-point iteration only refactors
    numerically.
    """

    def __init__(self, matrix, symbolic):
        self.A, self.F = matrix, symbolic

    @staticmethod
    def analyse(matrix):
        """The symbolic factor of a cvxopt ``spmatrix`` (lower triangle)."""
        from cvxopt import cholmod
        return cholmod.symbolic(matrix, uplo='L')

    @classmethod
    def factor(cls, matrix, symbolic):
        """The numeric factor, or None when the matrix is not positive definite."""
        from cvxopt import cholmod
        try:
            cholmod.numeric(matrix, symbolic)
        except ArithmeticError:
            return None
        return cls(matrix, symbolic)

    def solve(self, rhs):
        """X with M x = b."""
        from cvxopt import cholmod, matrix
        b = np.asarray(rhs, float)
        x = matrix(np.asfortranarray(b.reshape(b.shape[0], -1)))
        cholmod.solve(self.F, x)
        return np.array(x).reshape(b.shape)

SYM6 = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))    # the entries a <= b of a symmetric 3 x 3 block
DIAG6 = [0, 3, 5]                                          # ... and which of them are diagonal
SYM_A = [a for a, _ in SYM6]
SYM_B = [b for _, b in SYM6]


def inf_norm(a) -> float:
    """Max norm (0 for an empty array)."""
    return float(np.abs(a).max()) if a.size else 0.0


class SparseOp:
    """G (CSR) and G' (the same arrays read as CSC) as matrix-vector products on 1-D or (k, n) arrays.

    Calls scipy's compiled kernels (``csr_matvec`` / ``csc_matvec``) directly, which saves the
    ~10 us of Python dispatch per product that ``csr_matrix.__matmul__`` costs; falls back to
    scipy.sparse when they are unavailable.
    """

    def __init__(self, data, indices, indptr, shape):
        self.m, self.n = shape
        self.data = np.ascontiguousarray(data, dtype=float)
        self.indices = np.ascontiguousarray(indices, dtype=np.int64)
        self.indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        self.csr = None if _st is not None else sp.csr_matrix((self.data, self.indices, self.indptr), shape=shape)

    def mv(self, x):
        """G x for x (n,) or (k, n)."""
        if self.csr is not None:
            return (self.csr @ x.T).T
        return self._apply(_st.csr_matvec, self.m, self.n, x)

    def rmv(self, z):
        """G' z for z (m,) or (k, m)."""
        if self.csr is not None:
            return (self.csr.T @ z.T).T
        return self._apply(_st.csc_matvec, self.n, self.m, z)

    def _apply(self, kernel, n_out, n_in, v):
        """``kernel(n_out, n_in, indptr, indices, data, v, y)`` (y += G v or G' v) on v (n_in,) or on each row of (k, n_in)."""
        if v.ndim == 1:
            y = np.zeros(n_out)
            kernel(n_out, n_in, self.indptr, self.indices, self.data, np.ascontiguousarray(v), y)
            return y
        y = np.zeros((v.shape[0], n_out))
        for i in range(v.shape[0]):
            kernel(n_out, n_in, self.indptr, self.indices, self.data, np.ascontiguousarray(v[i]), y[i])
        return y

    def _entries(self, rows):
        """For rows ``rows`` of G: the position in ``rows`` (rid) and the storage index (idx) of each stored entry."""
        rows = np.asarray(rows, dtype=np.int64)
        start = self.indptr[rows]
        cnt = self.indptr[rows + 1] - start
        rid = np.repeat(np.arange(rows.size), cnt)
        idx = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt - start, cnt)
        return rid, idx

    def dense_rows(self, rows, out, scale=None, touch=None, block=1):
        """Add rows ``rows`` of G (times ``scale`` per row, if given) into the dense ``out`` (len(rows), n).

        ``touch`` (len(rows), n // block), if given, is set True where a row has an entry in a
        column block.
        """
        rid, idx = self._entries(rows)
        if idx.size == 0:
            return
        val = self.data[idx] if scale is None else self.data[idx] * np.asarray(scale, float)[rid]
        col = self.indices[idx]
        out[rid, col] += val                                   # (row, column) pairs are unique within a row set
        if touch is not None:
            touch[rid, col // block] = True

    def sparse_rows(self, rows, scale, out_row, n_out):
        """The matrix (n_out, n), CSR, whose row ``out_row[i]`` sums ``scale[i]`` times row ``rows[i]`` of G."""
        rid, idx = self._entries(rows)
        val = self.data[idx] * np.asarray(scale, float)[rid]
        return sp.csr_matrix((val, (np.asarray(out_row, np.int64)[rid], self.indices[idx])), shape=(n_out, self.n))


def dense_schur_solve(A, Hinv, touch, rhs):
    """The multipliers mu of ``(A H^-1 A') mu = rhs`` for dense active gradients A (na, nx) touching the drone blocks
    ``touch`` (na, n) and H^-1 block-diagonal (n, b, b): S by :func:`schur_blocks`, a dense Cholesky factor, the
    diagonal shifted by 1e-10 of its largest entry once when S is not positive definite (dependent gradients);
    None when it still is not.
    """
    na, (n, b, _) = A.shape[0], Hinv.shape
    S = schur_blocks(A.reshape(na, n, b), Hinv, touch)
    cS, info = dpotrf(S, lower=1, overwrite_a=0)
    if info != 0:
        S.flat[::na + 1] += 1e-10 * float(S.diagonal().max())
        cS, info = dpotrf(S, lower=1, overwrite_a=1)
        if info != 0:
            return None
    return dpotrs(cS, rhs, lower=1)[0]


def sparse_schur_solve(A, Hinv, rhs):
    """The multipliers mu of ``(A H^-1 A') mu = rhs`` for sparse active gradients A (na, nx) and H^-1 block-diagonal
    (n, b, b), or None when ``A H^-1 A'`` is not positive definite even after :func:`dense_schur_solve`'s shift
    (dependent gradients).

    The same system as :func:`dense_schur_solve`, for many active rows: S is as sparse as the rows'
    drones are (two rows couple only through a drone they share), and CHOLMOD factors it without forming it densely
    (analysis and factor per call: the active set changes the pattern).
    """
    from cvxopt import cholmod, matrix, spmatrix

    n, b, _ = Hinv.shape
    Hb = sp.bsr_matrix((Hinv, np.arange(n), np.arange(n + 1)), shape=(n * b, n * b))
    S = ((A @ Hb) @ A.T).tocoo()
    low = S.row >= S.col
    rr, cc, vv = S.row[low].astype(np.int64), S.col[low].astype(np.int64), S.data[low]
    na = A.shape[0]
    for shift in (0.0, 1e-10 * float(vv[rr == cc].max(initial=0.0))):
        M = spmatrix(matrix(np.where(rr == cc, vv + shift, vv)), matrix(rr), matrix(cc), (na, na))
        try:
            F = cholmod.symbolic(M, uplo='L')
            cholmod.numeric(M, F)
        except ArithmeticError:
            continue
        x = matrix(np.ascontiguousarray(rhs, dtype=float))
        cholmod.solve(F, x)
        return np.array(x).ravel()
    return None


SPARSE_SCHUR_MIN_ROWS = 300
SPARSE_SCHUR_MIN_VARS = 4000
"""The active-set step factors ``A H^-1 A'`` sparse (:func:`sparse_schur_solve`) above ``SPARSE_SCHUR_MIN_ROWS``
active rows or ``SPARSE_SCHUR_MIN_VARS`` variables (where the dense A alone would be large), dense (``dpotrf``)
otherwise."""


class BlasThreads:
    """Temporarily limit the threads of the OpenBLAS builds loaded by numpy and scipy (no-op if not found).

    Multithreaded BLAS on small dense factorisations pays off little, and on a loaded machine
    (several ROS processes, or other jobs on the two cores) OpenBLAS threads that wait for each
    other slow a 375 x 375 Cholesky factorisation down from ~1 ms to tens of ms.
    """

    _libs = None

    @classmethod
    def _load(cls):
        import scipy

        libs = []
        for mod in (np, scipy):
            base = os.path.dirname(os.path.dirname(mod.__file__))
            for path in glob.glob(os.path.join(base, f'{mod.__name__}.libs', '*openblas*.so*')):
                try:
                    lib = ctypes.CDLL(path)
                except OSError:
                    continue
                for get, put in (('scipy_openblas_get_num_threads64_', 'scipy_openblas_set_num_threads64_'),
                                 ('scipy_openblas_get_num_threads', 'scipy_openblas_set_num_threads'),
                                 ('openblas_get_num_threads', 'openblas_set_num_threads')):
                    if hasattr(lib, get) and hasattr(lib, put):
                        libs.append((getattr(lib, get), getattr(lib, put)))
                        break
        cls._libs = libs

    @classmethod
    @contextlib.contextmanager
    def limit(cls, n):
        """Context in which every found OpenBLAS uses at most ``n`` threads (None: unchanged)."""
        if n is None:
            yield
            return
        if cls._libs is None:
            cls._load()
        old = [get() for get, _ in cls._libs]
        for (_, put), k in zip(cls._libs, old):
            if k > n:
                put(int(n))
        try:
            yield
        finally:
            for (_, put), k in zip(cls._libs, old):
                if k > n:
                    put(int(k))


def schur_blocks(A3, Hinv, touch):
    """``A H^-1 A'`` (na, na) for A given per drone block, A3 (na, n, b), and H^-1 block-diagonal, (n, b, b);
    ``touch`` (na, n) marks the nonzero blocks of A.

    Each row of A touches one or two drones, so the product is summed per drone over the rows
    that touch it (padded to the busiest drone) rather than formed densely (na^2 n b flops).
    """
    na, n, b = A3.shape
    k_id, r_id = np.nonzero(touch.T)                       # sorted by drone, rows ascending
    cnt = np.bincount(k_id, minlength=n)
    width = int(cnt.max(initial=0))
    slot = np.arange(k_id.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    Ak = np.zeros((n, width, b))
    Ak[k_id, slot] = A3[r_id, k_id]
    rows = np.full((n, width), na)                         # padding goes to a dummy row na
    rows[k_id, slot] = r_id
    Sk = np.matmul(np.matmul(Ak, Hinv), Ak.transpose(0, 2, 1))
    flat = (rows[:, :, None] * (na + 1) + rows[:, None, :]).ravel()
    S = np.bincount(flat, weights=Sk.ravel(), minlength=(na + 1) ** 2).reshape(na + 1, na + 1)
    return np.ascontiguousarray(S[:na, :na])


class NewtonMatrixMixin:
    """The interior point's Newton matrix ``P + G' W^-2 G`` and its Cholesky factor (see the module docstring).

    Part of :class:`.structured.StructuredQP`: :meth:`_newton_static` runs once from
    :meth:`.assembly.AssemblyMixin._build_static` (it reads ``Tall``, ``nrow``, ``n``, ``hw``);
    :meth:`_factor` reads the per-solve data of :meth:`.assembly.AssemblyMixin._setup`
    (separation blocks ``Gk``/``GkT``, incidences ``Eabs``/``Eobs``, ``dup``, ``free``, ...)
    and the cost block ``Pblk_flat``.
    """

    def _newton_static(self):
        """The basis ``Qd`` (6 nrow, (3 H')^2) of the per-drone blocks and the reused dense buffer of the matrix."""
        hw = self.hw
        # Newton-matrix map of the per-drone blocks: Kd = sum_i sum_{a<=b} B_i[a, b] kron(T_i'T_i, E_ab + E_ba [a<b])
        O = np.einsum('ri,rj->rij', self.Tall, self.Tall)
        Qd = np.zeros((self.nrow, 6, 3 * hw, 3 * hw))
        for t, (a, b) in enumerate(SYM6):
            E = np.zeros((3, 3))
            E[a, b] = E[b, a] = 1.0
            Qd[:, t] = np.einsum('rij,ab->riajb', O, E).reshape(self.nrow, 3 * hw, 3 * hw)
        self.Qd = Qd.transpose(1, 0, 2, 3).reshape(6 * self.nrow, -1)          # rows (a<=b, i)
        self._mbuf = None                                      # the dense matrix, built on first use
        self._sparse_pattern = None                            # (key, symbolic factor, index maps) of the sparse path

    def _newton_blocks(self, Dl, B6):
        """The blocks of P + G' W^-2 G for the orthant weights Dl (ml,) and SOC blocks B6 (6, nq): the diagonal
        blocks Kd (n, 3H', 3H') and the coupling blocks (pair blocks Kp (P, 3H', 3H') or None, in pair order of
        ``pk``/``pl``, pairs given twice summed: (rows, cols, blocks)); see the module docstring.

        B6 holds the entries (a <= b) of the lower-right 3 x 3 block of W^-2 of each SOC.
        """
        n, H = self.n, self.h
        m3 = 3 * self.hw
        Bw = np.zeros((n, 6, self.nrow))
        Bw[:, :, :self.nsoc] = (B6.reshape(6, n, self.nsoc) * self.inv_t2).transpose(1, 0, 2)
        nb = self.nbox
        if nb:
            Bw[:, DIAG6, self.p0:] = (Dl[:nb] + Dl[nb:2 * nb]).reshape(n, H, 3).transpose(0, 2, 1)
        if self.free is not None:
            Bw[~self.free] = 0.0
        Kd = Bw.reshape(n, -1) @ self.Qd
        Kd += self.Pblk_flat
        coupling = None
        if self.nobs:
            d_obs = Dl[2 * nb + self.npair * H:].reshape(self.nobs, 1, H)
            Kd += self.Eobs @ np.matmul(self.GoT * d_obs, self.Go).reshape(self.nobs, -1)
        if self.npair:
            Kp = np.matmul(self.GkT * Dl[2 * nb:2 * nb + self.npair * H].reshape(self.npair, 1, H), self.Gk)
            Kd += self.Eabs @ Kp.reshape(self.npair, -1)
            if self.both_free is not None:
                Kp = Kp * self.both_free
            if self.dup is not None:                           # a pair given twice: sum its blocks
                uk, ul, inv = self.dup
                Ku = np.zeros((len(uk), m3, m3))
                np.add.at(Ku, inv, Kp)
                coupling = (uk, ul, -Ku)
            else:
                coupling = (self.pk, self.pl, -Kp)
        return Kd.reshape(n, m3, m3), coupling

    def _newton_matrix(self, Dl, B6):
        """P + G' W^-2 G, dense (nx, nx) C-ordered (:meth:`_newton_blocks`). Only the upper triangle of the
        coupling blocks (k < l) is written: ``dpotrf`` reads no more.
        """
        n, m3 = self.n, 3 * self.hw
        if self._mbuf is None:
            self._mbuf = np.zeros((n, m3, n, m3))
            st = self._mbuf.strides                            # view of the diagonal blocks (k, :, k, :)
            self._mdiag = np.lib.stride_tricks.as_strided(self._mbuf, shape=(n, m3, m3),
                                                          strides=(st[0] + st[2], st[1], st[3]))
        Kd, coupling = self._newton_blocks(Dl, B6)
        M = self._mbuf                                         # reused: no fresh pages to fault in
        M.fill(0.0)
        if coupling is not None:
            rows, cols, blocks = coupling
            M[rows, :, cols, :] = blocks
        self._mdiag[...] = Kd
        return M.reshape(self.nx, self.nx)

    def _factor(self, Dl, B6):
        """A factor of the Newton matrix with ``solve`` (the three paths of the module docstring), None if it is
        not positive definite even after a tiny diagonal shift.
        """
        if self.npair == 0 and self.nx > BLOCK_MIN_VARS:
            return self._factor_blocks(Dl, B6)
        if self.npair and self.nx > SPARSE_MIN_VARS:
            return self._factor_sparse(Dl, B6)
        M = self._newton_matrix(Dl, B6)
        c, info = dpotrf(M.T, lower=1, overwrite_a=1, clean=0)
        if info == 0:
            return DenseCholesky(c)
        M = self._newton_matrix(Dl, B6)
        d = M.flat[::self.nx + 1]
        M.flat[::self.nx + 1] = d * (1.0 + 1e-10) + 1e-12
        c, info = dpotrf(M.T, lower=1, overwrite_a=1, clean=0)
        return DenseCholesky(c) if info == 0 else None

    def _factor_blocks(self, Dl, B6):
        Kd, _ = self._newton_blocks(Dl, B6)
        for shift in (False, True):
            if shift:
                i = np.arange(Kd.shape[1])
                Kd[:, i, i] = Kd[:, i, i] * (1.0 + 1e-10) + 1e-12
            try:
                return BlockCholesky(np.linalg.cholesky(Kd))
            except np.linalg.LinAlgError:
                continue
        return None

    def _factor_sparse(self, Dl, B6):
        """The sparse path: the lower triangle of the block-sparse matrix, its symbolic analysis kept while the
        solve's pairs stay (a new pattern is analysed once).
        """
        from cvxopt import spmatrix

        Kd, (rows, cols, blocks) = self._newton_blocks(Dl, B6)
        n, b = Kd.shape[0], Kd.shape[1]
        key = (self.nx, rows.tobytes(), cols.tobytes())
        if self._sparse_pattern is None or self._sparse_pattern[0] != key:
            r, c = np.tril_indices(b)
            dr = (np.arange(n)[:, None] * b + r[None, :]).ravel()          # diagonal blocks, lower triangles
            dc = (np.arange(n)[:, None] * b + c[None, :]).ravel()
            # coupling block (k, l), k < l: entry (i, j) at row l b + j, column k b + i of the lower triangle
            ii, jj = np.meshgrid(np.arange(b), np.arange(b), indexing='ij')
            cr = (cols[:, None, None] * b + jj[None]).ravel()
            cc = (rows[:, None, None] * b + ii[None]).ravel()
            I, J = np.concatenate([dr, cr]), np.concatenate([dc, cc])
            # stored (column-major) position of each triplet: build with values 1..K and read them back
            A = spmatrix(np.arange(1.0, len(I) + 1.0).tolist(), I.tolist(), J.tolist(), (self.nx, self.nx))
            order = np.array(A.V, dtype=float).ravel().astype(np.int64) - 1
            diag = (I == J)[order]
            self._sparse_pattern = (key, SparseCholesky.analyse(A), (r, c), A, order, diag)
        _, symbolic, (r, c), A, order, diag = self._sparse_pattern
        vals = np.concatenate([Kd[:, r, c].ravel(), blocks.ravel()])[order]
        for shift in (False, True):
            if shift:
                vals = np.where(diag, vals * (1.0 + 1e-10) + 1e-12, vals)
            A.V = _cvx_matrix(vals)
            f = SparseCholesky.factor(A, symbolic)
            if f is not None:
                return f
        return None


def _cvx_matrix(values: np.ndarray):
    from cvxopt import matrix
    return matrix(np.ascontiguousarray(values, dtype=float))
