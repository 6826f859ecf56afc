"""A structure-exploiting interior-point solver for the convexified joint-MPC QP (drop-in for ``ConvexQP``).

Same problem as :class:`.mpc_fast.ConvexQP`, solved to the same optimum (not approximated):
the cost of Section 3.2, the exact double integrator, ``||u_k(h)|| <= u_max`` and
``||v_k(h)|| <= v_max`` as exact 2-norm second-order cones, the airspace (box rows, or the
cone ``||p_k(h) - c|| <= R - r_k``), the linearised separation half-spaces
``n . (p_k(h) - p_l(h)) >= r_k + r_l + SEP_MARGIN_M`` (or a given ``need`` instead of
r_k + r_l), optionally the terminal rest ``v_k(H) = 0`` and frozen drones (inputs fixed to
0). Same constructor and ``solve`` signature, same :class:`.mpc_fast.QPSolution`; in addition
``solve(obstacles=...)`` takes one-drone rows ``n . p_k(h) >= b(h)`` (a drone against a fixed
trajectory), which add to that drone's Newton block only.

Condensed form
--------------
Per drone and axis, positions and velocities are affine in the inputs (Section 3.1,
:func:`.prediction.condensed_matrices`): ``p(1..H) = p_free + Sp u``, ``v(1..H) = v0 + Sv u``
[m, m/s; u in m/s^2]. With terminal rest the last input is eliminated,
``u(H-1) = -v0/dt - sum_{j<H-1} u(j)``, so ``u = T w + c`` with ``T = [I; -1']`` (H x (H-1));
without it ``T = I``, ``c = 0``. The decision variable is ``w``, shape (N, H', 3) [m/s^2],
H' = H or H - 1. Every constraint of drone k reads ``y = T_i w_k + y_c`` for a row ``T_i`` of
``Tu = T``, ``Tv = Sv T`` or ``Tp = Sp T`` -- the *same* rows for every drone and axis -- and
the cost is ``1/2 w'P w + q'w`` with ``P = I_N (x) 2 T'(Sp' Qp Sp + qv Sv'Sv + r I) T (x) I_3``
(block-diagonal, one identical 3H' x 3H' block per drone; r > 0 makes it positive definite).

Conic standard form ``G w + s = h``, ``s in K``, K the product of

* nonnegative rows: the box ``p_a <= hi - r``, ``-p_a <= -(lo + r)`` and the separation rows;
* 4-dimensional second-order cones, each scaled to a unit bound: ``(1, u/u_max)``,
  ``(1, v/v_max)`` and, for a sphere, ``(1, (p - c)/(R - r))`` (a positive multiple of an
  exact cone constraint is the same constraint).

Cone vectors are stored "ragged structure of arrays": first the leading component of every
cone (orthant rows, then SOCs), then the three other SOC components as (3, nq) rows. An
orthant row is the cone {(s, 0, 0, 0)}, so scaling, Jordan products and step lengths use one
formula for all cones, each a few numpy calls on contiguous arrays.

Algorithm
---------
Primal-dual interior point on the homogeneous self-dual embedding of the QP (the formulation
of Clarabel, Goulart & Chen 2024): variables (w, s, z, tau, kappa), residuals

    r_x = P w + G'z + q tau,   r_z = G w + s - h tau,   r_tau = q'w + h'z + w'P w / tau + kappa,

Nesterov-Todd scaling W per cone (``W z = W^-1 s = lambda``: ``sqrt(s/z)`` on the orthant,
``eta [[w0, w1'], [w1, I + w1 w1'/(1 + w0)]]`` on a SOC), Mehrotra predictor-corrector with
``sigma = (1 - alpha_aff)^3`` and step fraction 0.99. Each Newton step solves the augmented
system ``[P G'; G -W^2] [dw; dz] = [r1; r2]`` through the reduced positive-definite system

    (P + G' W^-2 G) dw = r1 + G' W^-2 r2,      dz = W^-2 (G dw - r2),

whose matrix is block-diagonal per drone (cost, cones and box rows:
``sum_i (T_i'T_i) (x) B_i``, B_i the scaled 3 x 3 block of W^-2, one matrix product against
a precomputed basis) plus, for each separation pair (k, l), the coupling
``K_kl = sum_h d_h g_h g_h'`` (g_h = Tp_h (x) n_h, d_h the orthant weight z/s) added to the
(k,k) and (l,l) blocks and subtracted in (k,l). It is factorised by dense Cholesky (LAPACK
``dpotrf``, single-threaded BLAS by default: on a shared 2-core machine OpenBLAS threads
that wait for each other make it ten times slower); one factorisation serves the three
right-hand sides of an iteration (tau direction, predictor, corrector). Late in the solve W^-2
spans ~15 orders of magnitude and the reduced solution alone loses the dual residual, so
it is then refined once on the augmented system, whose residuals involve W^2 only. The slack
step comes from the primal row, ``ds = -eta r_z - G dw + h dtau``, so that the primal
residual shrinks exactly by ``1 - alpha eta``. G is a CSR matrix: its cone and box rows are
built once, the separation rows filled from a per-pair template every solve.

Warm start (default)
--------------------
Consecutive problems of the controller differ little: the second convexification of a tick
has the same state and pairs, the next tick is the same problem one step later. The last
solution (plan and multipliers; the same for the same state, otherwise shifted one step
earlier with the last step repeated, separation rows matched by pair) is used twice:

1. *Active-set path* (when N 3 H' <= ``active_set_max_vars``): a primal-dual active-set
   Newton method. The rows predicted active (orthant ``lam > s``, SOC
   ``alpha + (|y|^2 - 1)/2 > 0``) are held as equalities (``|y|^2 = 1`` for a cone) and the
   KKT system is solved by Newton steps, each a small dense Cholesky of ``A H^-1 A'``
   (``H = P + sum alpha G1'G1`` block-diagonal per drone); the active set is updated after
   every step. Once it settles, the point must pass the same ``Solved`` test as the
   interior-point method on the *whole* problem (primal feasibility of every row and cone,
   ``lam, alpha >= 0``, stationarity, gap) -- then it is the optimum (the problem is convex
   and strongly so). Typically 1-5 steps; otherwise (no settling within
   ``active_set_iter`` steps, dependent active gradients) the interior-point method runs.
2. *Interior point from the previous plan*: ``s = h - G w`` pushed ``warm_margin`` inside
   every cone and ``z = warm_mu s^-1``, a point on the central path; about 30 % fewer
   iterations than the cold start, which is used when a warm solve does not end ``Solved``
   or ``PrimalInfeasible``.

Termination (on ``w/tau``, ``s/tau``, ``z/tau``): ``Solved`` when the primal and dual
residuals are below ``tol_feas`` relative to the data and iterate norms and the duality gap
below ``tol_gap`` (absolute, or relative to the objective) -- Clarabel's default
tolerances; ``AlmostSolved`` when only the reduced tolerances were met when the method
stopped. ``PrimalInfeasible`` is reported only with a *verified* Farkas certificate: for z in
K* every feasible w satisfies ``h'z = (G'z)'w + s'z >= -||G'z|| X``, where
``X = u_max sqrt(N H')`` bounds ``||w||`` on the feasible set (each 3-block of w is an input
of norm <= u_max), so ``h'z + X ||G'z|| < 0`` proves that no feasible point exists. Other
statuses (``MaxIterations``, ``InsufficientProgress``, ``NumericalError``) return no inputs.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import math
import os
import time

import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dpotrf, dpotrs

try:                                                           # scipy's compiled sparse kernels (see _SparseOp)
    from scipy.sparse import _sparsetools as _st
except ImportError:                                            # pragma: no cover
    _st = None

from .domain import Domain
from .mpc_fast import _DOMAIN_MARGIN_M, SEP_MARGIN_M, QPSolution
from .prediction import condensed_matrices

__all__ = ['StructuredQP']

_STEP_FRACTION = 0.99
_REFINE_EPS, _REFINE_FRAC, _REFINE_STEPS = 1e-15, 1.0, 1   # when and how much to refine (see _ipm)
_SYM6 = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))   # the entries a <= b of a symmetric 3 x 3 block
_DIAG6 = [0, 3, 5]                                          # ... and which of them are diagonal
_SYM_A = [a for a, _ in _SYM6]
_SYM_B = [b for _, b in _SYM6]


class _SparseOp:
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
        if x.ndim == 1:
            y = np.zeros(self.m)
            _st.csr_matvec(self.m, self.n, self.indptr, self.indices, self.data, np.ascontiguousarray(x), y)
            return y
        y = np.zeros((x.shape[0], self.m))
        for i in range(x.shape[0]):
            _st.csr_matvec(self.m, self.n, self.indptr, self.indices, self.data, np.ascontiguousarray(x[i]), y[i])
        return y

    def dense_rows(self, rows, out, scale=None, touch=None, block=1):
        """Add rows ``rows`` of G (times ``scale`` per row, if given) into the dense ``out`` (len(rows), n).

        ``touch`` (len(rows), n // block), if given, is set True where a row has an entry in a
        column block.
        """
        rows = np.asarray(rows, dtype=np.int64)
        start = self.indptr[rows]
        cnt = self.indptr[rows + 1] - start
        total = int(cnt.sum())
        if total == 0:
            return
        rid = np.repeat(np.arange(rows.size), cnt)
        idx = np.arange(total) - np.repeat(np.cumsum(cnt) - cnt - start, cnt)
        val = self.data[idx] if scale is None else self.data[idx] * np.asarray(scale, float)[rid]
        col = self.indices[idx]
        out[rid, col] += val                                   # (row, column) pairs are unique within a row set
        if touch is not None:
            touch[rid, col // block] = True

    def rmv(self, z):
        """G' z for z (m,) or (k, m)."""
        if self.csr is not None:
            return (self.csr.T @ z.T).T
        if z.ndim == 1:
            y = np.zeros(self.n)
            _st.csc_matvec(self.n, self.m, self.indptr, self.indices, self.data, np.ascontiguousarray(z), y)
            return y
        y = np.zeros((z.shape[0], self.n))
        for i in range(z.shape[0]):
            _st.csc_matvec(self.n, self.m, self.indptr, self.indices, self.data, np.ascontiguousarray(z[i]), y[i])
        return y


class _BlasThreads:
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


def _one_change(active, lam, alpha, s, rho2):
    """The active sets (orthant rows, cones) after one change: drop the row or cone with the most negative
    multiplier, or else add the most violated one (``s < 0``, ``|y| > 1``); unchanged when neither exists.

    The primal-dual update (every change at once) can cycle between a few sets near a degenerate
    optimum (separation rows of one pair at neighbouring steps); one change at a time moves on.
    """
    iL, iQ = active
    lmin, amin = lam[iL].min(initial=0.0), alpha[iQ].min(initial=0.0)
    if min(lmin, amin) < 0.0:
        if lmin <= amin:
            return np.delete(iL, np.argmin(lam[iL])), iQ
        return iL, np.delete(iQ, np.argmin(alpha[iQ]))
    vL = -s
    vL[iL] = 0.0
    vQ = rho2 - 1.0
    vQ[iQ] = 0.0
    kL, kQ = int(np.argmax(vL)) if vL.size else -1, int(np.argmax(vQ)) if vQ.size else -1
    worst_L, worst_Q = (vL[kL] if kL >= 0 else 0.0), (vQ[kQ] if kQ >= 0 else 0.0)
    if max(worst_L, worst_Q) <= 1e-9:
        return iL, iQ
    if worst_L >= worst_Q:
        return np.union1d(iL, [kL]), iQ
    return iL, np.union1d(iQ, [kQ])


def _schur_blocks(A3, Hinv, touch):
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


def _inf(a) -> float:
    """Max norm (0 for an empty array)."""
    return float(np.abs(a).max()) if a.size else 0.0


class StructuredQP:
    """The convexified joint MPC (same problem as :class:`.mpc_fast.ConvexQP`), structured interior point.

    Parameters
    ----------
    radii : array (N,)
        Safety radii [m].
    domain : Domain
        Airspace (box or sphere).
    horizon, dt : int, float
        H [steps], step [s].
    v_max, u_max : float
        Limits [m/s], [m/s^2] (2-norms).
    q_position, q_velocity, r_input, q_terminal : float
        Weights of Section 3.2 (Qp = q_position I, ...) and the extra terminal position weight.
    terminal_rest : bool
        Add v(H) = 0 (eliminated: the last input becomes a function of the others).
    max_iter : int
        Interior-point iteration limit.
    tol_feas, tol_gap : float
        Relative primal/dual residual and (absolute or relative) duality-gap tolerances of ``Solved``.
    tol_feas_reduced, tol_gap_reduced : float
        The same for ``AlmostSolved``.
    warm_start : bool
        Start from the previous solution (see the module docstring); ``reset`` forgets it.
    warm_mu, warm_margin : float
        Central-path parameter mu0 and the interior margin of the warm start (scaled units).
    blas_threads : int or None
        OpenBLAS threads during a solve (restored afterwards; None leaves them alone).
    input_block : int
        Move blocking: this many consecutive steps share one input (1 = every step its own input;
        2 halves the variables, and the dense factorisation costs an eighth). The constraints
        stay on every step, so a solution is still feasible for the fine problem; only the
        optimum is over the coarser inputs.
    active_set_max_vars, active_set_iter : int
        The warm active-set path is tried when N 3 H' <= ``active_set_max_vars`` (0: never;
        the default 800 covers N = 50, H = 5: measured at N = 25 it halves the nominal solve,
        median 46 -> 13 ms; the braking QP, whose active set changes much from tick to tick,
        runs it off),
        with at most ``active_set_iter`` Newton steps before the interior-point method takes over;
        when the sets cycle, up to ``active_set_single_iter`` more with one change per step.

    Notes
    -----
    ``solve`` returns a :class:`.mpc_fast.QPSolution` exactly like ``ConvexQP.solve``;
    ``iterations`` counts interior-point iterations plus the Newton steps of the active-set
    path. ``r_input`` must be positive (as the scenario validation demands), which makes P
    positive definite. An instance keeps the last solution for its warm start (``reset``
    forgets it), so it is not meant to be shared between threads.
    """

    def __init__(self, radii, domain: Domain, horizon: int, dt: float, v_max: float, u_max: float,
                 q_position: float, q_velocity: float, r_input: float, q_terminal: float = 0.0,
                 terminal_rest: bool = False, max_iter: int = 80, tol_feas: float = 1e-8, tol_gap: float = 1e-8,
                 tol_feas_reduced: float = 1e-4, tol_gap_reduced: float = 5e-5, warm_start: bool = True,
                 warm_mu: float = 1e-2, warm_margin: float = 1e-3, blas_threads: int | None = 1,
                 active_set_max_vars: int = 800, active_set_iter: int = 12, active_set_single_iter: int = 12,
                 input_block: int = 1):
        self.input_block = int(input_block)
        if self.input_block < 1:
            raise ValueError(f'input_block: must be >= 1, got {input_block}')
        self.radii = np.asarray(radii, float).reshape(-1)
        self.n = len(self.radii)
        self.h = int(horizon)
        self.dt = float(dt)
        self.domain = domain
        self.v_max, self.u_max = float(v_max), float(u_max)
        self.terminal_rest = bool(terminal_rest)
        self.weights = (float(q_position), float(q_velocity), float(r_input), float(q_terminal))
        self.max_iter = int(max_iter)
        self.tol_feas, self.tol_gap = float(tol_feas), float(tol_gap)
        self.tol_feas_red, self.tol_gap_red = float(tol_feas_reduced), float(tol_gap_reduced)
        self.sphere = domain.kind == 'sphere'
        self.warm_start = bool(warm_start)
        self.warm_mu, self.warm_margin = float(warm_mu), float(warm_margin)
        self.blas_threads = blas_threads
        self.active_set_max_vars, self.active_set_iter = int(active_set_max_vars), int(active_set_iter)
        self.active_set_single_iter = int(active_set_single_iter)
        self._last = None
        self._build_static()

    # -- static data -------------------------------------------------------------------------------------
    def _build_static(self):
        n, H, dt = self.n, self.h, self.dt
        qp, qv, r, qt = self.weights
        Sp, Sv = condensed_matrices(H, dt)
        self.Sp, self.Sv = Sp, Sv
        # Move blocking: input_block consecutive steps share one input (u = M u_b); every constraint stays on every
        # step. Terminal rest eliminates the last block: sum_b len_b u_b = -v0 / dt.
        nb = -(-H // self.input_block)
        M = np.zeros((H, nb))
        M[np.arange(H), np.arange(H) // self.input_block] = 1.0
        self.block_len = M.sum(axis=0)
        if self.terminal_rest:
            if nb < 2:
                raise ValueError('input_block: terminal rest needs at least two input blocks in the horizon')
            T = M @ np.vstack([np.eye(nb - 1), -(self.block_len[:-1] / self.block_len[-1])[None, :]])
        else:
            T = M
        self.T = T
        self._c_rest = M[:, -1] / self.block_len[-1]              # u = T w + c: c = _c_rest (-v0 / dt) with rest
        hw = self.hw = T.shape[1]                              # H'
        hv = self.hv = H - 1 if self.terminal_rest else H      # with v(H) = 0 the last speed cone is void
        self.Tall = np.vstack([T, (Sv @ T)[:hv], Sp @ T])      # rows: u(0..H-1), v(1..hv), p(1..H)
        self.nrow = self.Tall.shape[0]
        self.p0 = H + hv                                       # first position row
        self.Tp = self.Tall[self.p0:]
        self.nsoc = H + hv + (H if self.sphere else 0)         # the SOC rows are the first nsoc rows
        # Newton-matrix map of the per-drone blocks: Kd = sum_i sum_{a<=b} B_i[a, b] kron(T_i'T_i, E_ab + E_ba [a<b])
        O = np.einsum('ri,rj->rij', self.Tall, self.Tall)
        Qd = np.zeros((self.nrow, 6, 3 * hw, 3 * hw))
        for t, (a, b) in enumerate(_SYM6):
            E = np.zeros((3, 3))
            E[a, b] = E[b, a] = 1.0
            Qd[:, t] = np.einsum('rij,ab->riajb', O, E).reshape(self.nrow, 3 * hw, 3 * hw)
        self.Qd = Qd.transpose(1, 0, 2, 3).reshape(6 * self.nrow, -1)          # rows (a<=b, i)
        qpos = np.full(H, qp)
        qpos[-1] += qt
        Hs = Sp.T @ (qpos[:, None] * Sp) + qv * Sv.T @ Sv + r * np.eye(H)
        self.Pm = 2.0 * T.T @ Hs @ T                           # per drone and axis (H' x H')
        self.Pblk_flat = np.kron(self.Pm, np.eye(3)).ravel()
        self._Pinv = np.linalg.inv(np.kron(self.Pm, np.eye(3)))  # H^-1 of a drone without active cones
        # linear cost: q = 2 T'[Hs c + Sp' Qp (pf - g) + qv Sv' 1 v0]
        self.Lc = 2.0 * T.T @ Hs
        self.Lp = 2.0 * T.T @ Sp.T * qpos[None, :]
        self.Lv = 2.0 * qv * T.T @ Sv.T @ np.ones(H)
        # SOC bounds t (N, nsoc)
        t = np.empty((n, self.nsoc))
        t[:, :H] = self.u_max
        t[:, H:H + hv] = self.v_max
        if self.sphere:
            t[:, H + hv:] = (self.domain.radius - self.radii - _DOMAIN_MARGIN_M)[:, None]
        self.inv_t = 1.0 / t
        self.inv_t2 = self.inv_t ** 2
        self.nx = n * hw * 3
        self.nq = n * self.nsoc
        self.nbox = 0 if self.sphere else n * H * 3
        if not self.sphere:
            lo, hi = self.domain.bounding_box
            rr = self.radii[:, None, None] + _DOMAIN_MARGIN_M
            self.box_hi = np.asarray(hi, float) - rr           # (N, 1, 3)
            self.box_lo = np.asarray(lo, float) + rr
        self.x_bound = self.u_max * math.sqrt(max(self.nx / 3, 1))
        self._ar = np.arange(n)
        m3 = 3 * hw
        self._mbuf = np.zeros((n, m3, n, m3))
        st = self._mbuf.strides                                # view of the diagonal blocks (k, :, k, :)
        self._mdiag = np.lib.stride_tricks.as_strided(self._mbuf, shape=(n, m3, m3), strides=(st[0] + st[2], st[1], st[3]))
        self._hdt = (np.arange(1, H + 1) * dt)[None, :, None]
        self._static_rows()
        self._sep_template()

    def _col(self, k, j, a):
        return (np.asarray(k) * self.hw + np.asarray(j)) * 3 + np.asarray(a)

    def _static_rows(self):
        """CSR pieces (data, column indices, row counts) of the box rows and of the SOC rows.

        Row order of G (the cone layout): orthant rows [box upper; box lower; separation], then
        the first component of every SOC (empty rows: the bound is constant), then component 1
        of every SOC, component 2, component 3 ("structure of arrays").
        """
        n, H, hw, nsoc = self.n, self.h, self.hw, self.nsoc
        if not self.sphere:                                    # row (k, h, a): +-Tp[h] on axis a of drone k
            k, h, a, j = np.meshgrid(np.arange(n), np.arange(H), np.arange(3), np.arange(hw), indexing='ij')
            val = self.Tp[h, j]
            keep = val != 0
            cols = self._col(k, j, a)[keep]
            cnt = keep.reshape(n * H * 3, hw).sum(axis=1)
            self.box_csr = (np.concatenate([val[keep], -val[keep]]), np.concatenate([cols, cols]), np.concatenate([cnt, cnt]))
        # SOC (k, i), component a + 1: -Tall[i] / t[k, i] on axis a
        a, k, i, j = np.meshgrid(np.arange(3), np.arange(n), np.arange(nsoc), np.arange(hw), indexing='ij')
        val = -self.Tall[i, j] * self.inv_t[k, i]
        keep = val != 0
        cnt = np.concatenate([np.zeros(n * nsoc, np.int64), keep.reshape(3 * n * nsoc, hw).sum(axis=1)])
        self.soc_csr = (val[keep], self._col(k, j, a)[keep], cnt)

    def _sep_template(self):
        """Entries of one pair's H separation rows, in row order: (h, side, column offset, axis, Tp value)."""
        H, hw = self.h, self.hw
        h, side, j, a = np.meshgrid(np.arange(H), np.arange(2), np.arange(hw), np.arange(3), indexing='ij')
        val = self.Tp[h, j] * np.where(side == 0, -1.0, 1.0)
        keep = val != 0
        self.tpl = (h[keep], side[keep], (j * 3 + a)[keep], a[keep], val[keep])
        self.tpl_cnt = keep.reshape(H, -1).sum(axis=1)
        one = keep & (side == 0)                               # a one-drone (obstacle) row: the k side only
        self.tpl_obs = (h[one], (j * 3 + a)[one], a[one], val[one])
        self.tpl_cnt_obs = one.reshape(H, -1).sum(axis=1)

    # -- per-solve data ---------------------------------------------------------------------------------
    def _setup(self, states, goals, pairs, normals, dist, frozen, obstacles=None):
        """Linear cost q, right-hand side h, the CSR matrix G and the separation data of one solve.

        ``dist`` (P,) are the required distances plus margin [m]; a ``frozen`` drone keeps w = 0:
        its columns of G and entries of q are zero and its Newton block is just P (its constant
        constraint rows stay and are checked like any other). ``obstacles`` (drones (Q,), unit
        normals (Q, H, 3), bounds (Q, H) [m], margin included) are one-drone rows
        ``n . p_k(h) >= bound``, placed after the pair rows.
        """
        n, H, hw = self.n, self.h, self.hw
        x0 = np.asarray(states, float).reshape(n, 6)
        g = np.asarray(goals, float).reshape(n, 3)
        v0 = x0[:, None, 3:]
        c = np.zeros((n, H, 3))
        if self.terminal_rest:
            c[...] = self._c_rest[None, :, None] * (-x0[:, None, 3:] / self.dt)
        pf = x0[:, None, :3] + self._hdt * v0
        pc = pf + self.Sp @ c                                  # positions at w = 0 (N, H, 3)
        self.c, self.pc = c, pc
        q = self.Lc @ c + self.Lp @ (pf - g[:, None, :]) + self.Lv[None, :, None] * v0
        if frozen is not None:
            q[frozen] = 0.0
        self.q = q.ravel()
        self.free = None if frozen is None else ~frozen
        npair = self.npair = len(pairs)
        nobs = self.nobs = 0 if obstacles is None else len(obstacles[0])
        self.dup, self.both_free = None, None
        ml = self.nbox * 2 + (npair + nobs) * H
        nq = self.nq
        self.ml, self.nc = ml, ml + nq
        m = self.m = ml + 4 * nq
        hv = np.empty(m)
        hl = hv[:ml]                                           # orthant rows
        nb = self.nbox
        if nb:
            hl[:nb] = (self.box_hi - pc).ravel()
            hl[nb:2 * nb] = (pc - self.box_lo).ravel()
        hv[ml:ml + nq] = 1.0                                   # SOC rows: (1, y_c / t)
        y = np.empty((n, self.nsoc, 3))
        y[:, :H] = c
        y[:, H:self.p0] = (v0 + self.Sv @ c)[:, :self.hv]
        if self.sphere:
            y[:, self.p0:] = pc - self.domain.center
        y *= self.inv_t[..., None]
        hv[ml + nq:].reshape(3, nq)[...] = y.reshape(nq, 3).T
        data, ind, cnt = [], [], []
        if nb:
            data.append(self.box_csr[0])
            ind.append(self.box_csr[1])
            cnt.append(self.box_csr[2])
        if npair:
            k, l = pairs[:, 0], pairs[:, 1]
            hl[2 * nb:2 * nb + npair * H] = (np.sum(normals * (pc[k] - pc[l]), axis=-1) - dist[:, None]).ravel()
            Eabs = np.zeros((n, npair))                        # |incidence|, drones x pairs
            ar = np.arange(npair)
            Eabs[k, ar] = 1.0
            Eabs[l, ar] = 1.0
            if frozen is not None:
                Eabs[frozen] = 0.0
                self.both_free = (~frozen[k] & ~frozen[l]).astype(float)[:, None, None]
            self.Eabs = Eabs
            Gk = (self.Tp[None, :, :, None] * normals[:, :, None, :]).reshape(npair, H, 3 * hw)
            self.Gk, self.GkT = Gk, Gk.transpose(0, 2, 1).copy()
            self.pk, self.pl = k, l
            keys = k * n + l
            if npair > 1 and not np.all(keys[1:] > keys[:-1]):
                uniq, inv = np.unique(keys, return_inverse=True)
                if len(uniq) < npair:
                    self.dup = (uniq // n, uniq % n, inv)
            th, ts, toff, ta, tv = self.tpl
            base = pairs * (hw * 3)
            ind.append((base[:, ts] + toff).ravel())
            data.append((normals[:, th, ta] * tv).ravel())
            cnt.append(np.tile(self.tpl_cnt, npair))
        if nobs:
            ok, on, ob = obstacles
            hl[2 * nb + npair * H:] = (np.sum(on * pc[ok], axis=-1) - ob).ravel()
            Eobs = np.zeros((n, nobs))
            Eobs[ok, np.arange(nobs)] = 1.0
            if frozen is not None:
                Eobs[frozen] = 0.0
            self.Eobs = Eobs
            Go = (self.Tp[None, :, :, None] * on[:, :, None, :]).reshape(nobs, H, 3 * hw)
            self.Go, self.GoT = Go, Go.transpose(0, 2, 1).copy()
            th, toff, ta, tv = self.tpl_obs
            ind.append(((ok * (hw * 3))[:, None] + toff[None, :]).ravel())
            data.append((on[:, th, ta] * tv).ravel())
            cnt.append(np.tile(self.tpl_cnt_obs, nobs))
        data.append(self.soc_csr[0])
        ind.append(self.soc_csr[1])
        cnt.append(self.soc_csr[2])
        indptr = np.zeros(m + 1, dtype=np.int64)
        np.cumsum(np.concatenate(cnt), out=indptr[1:])
        data, ind = np.concatenate(data), np.concatenate(ind)
        if frozen is not None:
            data[frozen[ind // (3 * hw)]] = 0.0
        self.G = _SparseOp(data, ind, indptr, (m, self.nx))
        self.hvec = hv

    # -- the Newton matrix ---------------------------------------------------------------------------------
    def _newton_matrix(self, Dl, B6):
        """P + G' W^-2 G, dense (nx, nx) C-ordered, for the orthant weights Dl (ml,) and SOC blocks B6 (6, nq).

        B6 holds the entries (a <= b) of the lower-right 3 x 3 block of W^-2 of each SOC. Only the
        upper triangle of the coupling blocks (k < l) is written: ``dpotrf`` reads no more.
        """
        n, H = self.n, self.h
        m3 = 3 * self.hw
        Bw = np.zeros((n, 6, self.nrow))
        Bw[:, :, :self.nsoc] = (B6.reshape(6, n, self.nsoc) * self.inv_t2).transpose(1, 0, 2)
        nb = self.nbox
        if nb:
            Bw[:, _DIAG6, self.p0:] = (Dl[:nb] + Dl[nb:2 * nb]).reshape(n, H, 3).transpose(0, 2, 1)
        if self.free is not None:
            Bw[~self.free] = 0.0
        Kd = Bw.reshape(n, -1) @ self.Qd
        Kd += self.Pblk_flat
        M = self._mbuf                                         # reused: no fresh pages to fault in
        M.fill(0.0)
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
                M[uk, :, ul, :] = -Ku
            else:
                M[self.pk, :, self.pl, :] = -Kp
        self._mdiag[...] = Kd.reshape(n, m3, m3)
        return M.reshape(self.nx, self.nx)

    def _factor(self, Dl, B6):
        """Cholesky factor (lower, Fortran order) of the Newton matrix; a tiny diagonal shift if it fails."""
        M = self._newton_matrix(Dl, B6)
        c, info = dpotrf(M.T, lower=1, overwrite_a=1, clean=0)
        if info == 0:
            return c
        M = self._newton_matrix(Dl, B6)
        d = M.flat[::self.nx + 1]
        M.flat[::self.nx + 1] = d * (1.0 + 1e-10) + 1e-12
        c, info = dpotrf(M.T, lower=1, overwrite_a=1, clean=0)
        return c if info == 0 else None

    # -- solve -----------------------------------------------------------------------------------------------
    def solve(self, states: np.ndarray, goals: np.ndarray, pairs: np.ndarray, normals: np.ndarray,
              need: np.ndarray | None = None, frozen: np.ndarray | None = None, accept=None,
              obstacles=None) -> QPSolution:
        """Solve for states (N, 6), goals (N, 3), kept pairs (P, 2) with unit normals (P, H, 3).

        Parameters
        ----------
        states : array (N, 6)
            Current positions [m] and velocities [m/s].
        goals : array (N, 3)
            Goal positions [m].
        pairs : array (P, 2) of int
            Drone pairs (k, l) with a linearised separation row at every step.
        normals : array (P, H, 3)
            Unit normals n of ``n . (p_k(h+1) - p_l(h+1)) >= d_kl + SEP_MARGIN_M``, h = 0..H-1.
        need : array (P,), optional
            Required distances d_kl [m] replacing r_k + r_l (as in ``ConvexQP.solve``).
        frozen : array (N,) of bool, optional
            Drones whose inputs are fixed to zero (``ConvexQP`` sets their input bound to 0).
        accept : callable, optional
            ``accept(inputs (N, H, 3)) -> bool``, asked at every interior-point iterate (from
            the third on): when it returns True the solve stops there with status
            ``Accepted``. For feasibility problems such as the safety filter's braking
            problem, where any plan that passes the true constraints will do and optimality
            is not needed.
        obstacles : tuple (drones (Q,), normals (Q, H, 3), offsets (Q, H)), optional
            One-drone separation rows ``n . p_k(h+1) >= offset(h) + SEP_MARGIN_M`` [m]: drone k
            against a trajectory that is not a variable (with ``offset = d + n . p_fixed(h+1)``
            the linearised separation from a drone following p_fixed). They add to drone k's
            Newton block only, so a problem over a few drones among fixed others stays small.

        Returns
        -------
        QPSolution
            Optimal inputs (N, H, 3) [m/s^2] (None unless solved), status, iterations, time [s],
            active separation rows (slack < 1e-6 m) as (k, l, h).
        """
        t0 = time.perf_counter()
        x0 = np.asarray(states, float).reshape(self.n, 6)
        pairs_in = np.asarray(pairs, int).reshape(-1, 2)
        normals_in = np.asarray(normals, float).reshape(len(pairs_in), self.h, 3)
        if need is None:
            d_in = self.radii[pairs_in[:, 0]] + self.radii[pairs_in[:, 1]] + SEP_MARGIN_M
        else:
            d_in = np.asarray(need, float).reshape(len(pairs_in)) + SEP_MARGIN_M
        fz = None if frozen is None or not np.any(frozen) else np.asarray(frozen, bool).reshape(self.n)
        if len(pairs_in) and np.any(pairs_in[:, 0] == pairs_in[:, 1]):      # 0 >= d + margin > 0: never feasible
            return QPSolution(None, 'PrimalInfeasible', 0, time.perf_counter() - t0, [])
        if fz is not None and self.terminal_rest and np.any(x0[fz, 3:] != 0):  # u = 0 cannot reach v(H) = 0
            return QPSolution(None, 'PrimalInfeasible', 0, time.perf_counter() - t0, [])
        pr, nr = pairs_in, normals_in
        swap = pr[:, 0] > pr[:, 1]
        if swap.any():                                         # k < l, the same half-spaces
            pr = np.where(swap[:, None], pr[:, ::-1], pr)
            nr = np.where(swap[:, None, None], -nr, nr)
        obs = None
        if obstacles is not None and len(obstacles[0]):
            ok = np.asarray(obstacles[0], int).reshape(-1)
            obs = (ok, np.asarray(obstacles[1], float).reshape(len(ok), self.h, 3),
                   np.asarray(obstacles[2], float).reshape(len(ok), self.h) + SEP_MARGIN_M)
            if ok.min() < 0 or ok.max() >= self.n:
                raise ValueError(f'obstacles: drone indices must be in [0, {self.n}), got {ok.min()}..{ok.max()}')
        self._setup(x0, goals, pr, nr, d_in, fz, obs)
        self._duals = None
        self._accept = accept
        if self.hw == 0:
            w, status, iters = self._trivial()
        else:
            same = self._last is not None and np.array_equal(self._last[0], x0)
            guess = self._warm_guess(same, fz)
            w, status, iters = None, 'NotRun', 0
            with _BlasThreads.limit(self.blas_threads):
                if guess is not None and fz is None and self.dup is None and self.nx <= self.active_set_max_vars:
                    lam, alpha = self._predicted_duals(same, pr)
                    w, status, iters = self._active_set(guess, lam, alpha)
                if w is None:
                    w, status, it2 = self._ipm(guess)
                    iters += it2
                    if guess is not None and status not in ('Solved', 'Accepted', 'PrimalInfeasible'):
                        w2, status2, it3 = self._ipm(None)     # the warm start did not work out: start cold
                        iters += it3
                        if w2 is not None or w is None:
                            w, status = w2, status2
        inputs, active = None, []
        if w is not None:
            w = w.reshape(self.n, self.hw, 3)
            inputs = self.T @ w + self.c
            if self.warm_start:
                keys = pr[:, 0] * self.n + pr[:, 1]
                self._last = (x0.copy(), inputs, self._duals, keys)
            if len(pairs_in):
                pos = self.pc + self.Tp @ w
                k, l = pairs_in[:, 0], pairs_in[:, 1]
                slack = np.sum(normals_in * (pos[k] - pos[l]), axis=-1) - d_in[:, None]
                active = [(int(pairs_in[p][0]), int(pairs_in[p][1]), int(h) + 1) for p, h in np.argwhere(slack < 1e-6)]
        return QPSolution(inputs, status, iters, time.perf_counter() - t0, active)

    def reset(self) -> None:
        """Forget the warm start."""
        self._last = None

    def _warm_guess(self, same, frozen):
        """Starting inputs w from the last solution: the same plan for the same state, else shifted by one step."""
        if not self.warm_start or self._last is None:
            return None
        u = self._last[1]
        if not same:
            u = np.concatenate([u[:, 1:], u[:, -1:]], axis=1)
        w = u[:, ::self.input_block][:, :self.hw].copy()      # one input per block
        if frozen is not None:
            w[frozen] = 0.0
        return w.ravel()

    def _predicted_duals(self, same, pairs):
        """Multipliers of the last solution mapped onto this problem's rows (orthant lam (ml,), SOC alpha (nq,)).

        Same state: taken as they are (same rows); otherwise shifted one step earlier in the
        horizon (the last step repeated), separation rows matched by pair. Unknown rows get 0.
        """
        if self._last[2] is None:
            return np.zeros(self.ml), np.zeros(self.nq)
        lam_old, alpha_old = self._last[2]
        keys_old = self._last[3]
        n, H, nb = self.n, self.h, self.nbox
        keys = pairs[:, 0] * n + pairs[:, 1]
        if same and np.array_equal(keys, keys_old) and lam_old.size == self.ml:
            return lam_old, alpha_old
        lam = np.zeros(self.ml)
        box_old = lam_old[:2 * nb].reshape(2, n, H if nb else 0, 3)
        sep_old = lam_old[2 * nb:2 * nb + len(keys_old) * H].reshape(-1, H)
        if not same:
            box_old = np.concatenate([box_old[:, :, 1:], box_old[:, :, -1:]], axis=2)
            sep_old = np.concatenate([sep_old[:, 1:], sep_old[:, -1:]], axis=1)
            a = alpha_old.reshape(n, self.nsoc)
            cuts = [0, H, self.p0] + ([self.nsoc] if self.sphere else [])
            alpha_old = np.concatenate([np.concatenate([a[:, i:j][:, 1:], a[:, j - 1:j]], axis=1)
                                        for i, j in zip(cuts[:-1], cuts[1:])], axis=1).ravel()
        lam[:2 * nb] = box_old.ravel()
        if len(keys) and len(keys_old):
            order = np.argsort(keys_old)
            pos = np.clip(np.searchsorted(keys_old[order], keys), 0, len(keys_old) - 1)
            hit = keys_old[order][pos] == keys
            sep = np.zeros((len(keys), H))
            sep[hit] = sep_old[order[pos[hit]]]
            lam[2 * nb:2 * nb + len(keys) * H] = sep.ravel()
        return lam, alpha_old

    def _active_set(self, w, lam, alpha):
        """Primal-dual active-set Newton method from a predicted solution; (w, 'Solved', iterations) or (None, ...).

        With the active rows A (orthant rows with ``lam - s > 0``, SOCs with
        ``alpha + (|y|^2 - 1)/2 > 0``) fixed, the KKT conditions are the smooth system

            P w + q + sum lam_i g_i + sum alpha_c a_c(w) = 0,   g_i'w = h_i,   (|y_c(w)|^2 - 1)/2 = 0,

        (``a_c = -G1_c' y_c`` the gradient of (|y_c|^2 - 1)/2), solved by Newton steps:
        ``H = P + sum alpha_c G1_c'G1_c`` is block-diagonal per drone, so the step is
        ``S mu = A H^-1 r + F`` with ``S = A H^-1 A'`` (dense Cholesky, A the active gradients).
        The active set is updated after each step. The result is accepted only when it passes
        the IPM's own ``Solved`` test on the full problem -- primal feasibility of every row and
        cone, dual feasibility (lam, alpha >= 0, z = (alpha, -alpha y) in K*), stationarity and
        gap -- so it is the optimum; otherwise the interior-point method runs.
        """
        n, hw, ml, nq, nc = self.n, self.hw, self.ml, self.nq, self.nc
        m3 = 3 * hw
        G = self.G
        hl, h1 = self.hvec[:ml], self.hvec[nc:].reshape(3, nq)
        Pm, q, shp = self.Pm, self.q, (n, hw, 3)
        lam, alpha = np.maximum(lam, 0.0), np.maximum(alpha, 0.0)
        prev, seen, last, single = None, set(), None, False
        for it in range(1, self.active_set_iter + self.active_set_single_iter + 1):
            Gw = G.mv(w)
            s = hl - Gw[:ml]
            y = h1 - Gw[nc:].reshape(3, nq)
            rho2 = np.add.reduce(y * y, axis=0)
            if single:
                iL, iQ = _one_change(last, lam, alpha, s, rho2)
            else:
                iL = np.flatnonzero(lam > s)
                iQ = np.flatnonzero(alpha + 0.5 * (rho2 - 1.0) > 0.0)
            key = (iL.tobytes(), iQ.tobytes())
            if key == prev:                                    # active set settled: check the KKT conditions
                if self._kkt_verified(w, s, y, rho2, lam, alpha):
                    self._duals = (lam, alpha)
                    return w, 'Solved', it - 1
            elif key in seen and not single:                   # the sets cycle: from here one change at a time
                single = True
                iL, iQ = _one_change(last, lam, alpha, s, rho2)
                key = (iL.tobytes(), iQ.tobytes())
            elif key in seen or (it > self.active_set_iter and not single):
                return None, 'ActiveSetFailed', it             # leave it to the IPM
            seen.add(key)
            prev, last = key, (iL, iQ)
            # Newton step for this active set. H^-1 per drone: P^-1 unless one of its cones is active.
            Hinv = np.empty((n, m3, m3))
            Hinv[...] = self._Pinv
            alpha_d = np.maximum(alpha, 0.0).reshape(n, self.nsoc)
            hot = np.flatnonzero(alpha_d.max(axis=1) > 0.0)
            if hot.size:
                Bw = np.zeros((hot.size, 6, self.nrow))
                Bw[:, _DIAG6, :self.nsoc] = (alpha_d[hot] * self.inv_t2[hot])[:, None, :]
                try:
                    Hinv[hot] = np.linalg.inv((Bw.reshape(hot.size, -1) @ self.Qd + self.Pblk_flat).reshape(-1, m3, m3))
                except np.linalg.LinAlgError:
                    break
            # active gradients A: orthant rows of G, and -sum_a y_a G1_a for the active cones
            na = iL.size + iQ.size
            A = np.zeros((na, self.nx))
            touch = np.zeros((na, n), bool)
            G.dense_rows(iL, A[:iL.size], touch=touch[:iL.size], block=m3)
            for a in range(3):
                G.dense_rows(nc + a * nq + iQ, A[iL.size:], -y[a, iQ], touch[iL.size:], m3)
            r = -((Pm @ w.reshape(shp)).ravel() + q)
            if na:
                S = _schur_blocks(A.reshape(na, n, m3), Hinv, touch)  # A H^-1 A'
                cS, info = dpotrf(S, lower=1, overwrite_a=0)
                if info != 0:                                  # dependent active gradients: regularise once
                    S.flat[::na + 1] += 1e-10 * float(S.diagonal().max())
                    cS, info = dpotrf(S, lower=1, overwrite_a=1)
                    if info != 0:
                        return None, 'ActiveSetFailed', it
                Hr = np.matmul(Hinv, r.reshape(n, m3, 1)).ravel()
                mu = dpotrs(cS, A @ Hr + np.concatenate([-s[iL], 0.5 * (rho2[iQ] - 1.0)]), lower=1)[0]
                r -= A.T @ mu
            else:
                mu = np.zeros(0)
            w = w + np.matmul(Hinv, r.reshape(n, m3, 1)).ravel()
            lam = np.zeros(ml)
            lam[iL] = mu[:len(iL)]
            alpha = np.zeros(nq)
            alpha[iQ] = mu[len(iL):]
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(mu))):
                break
        return None, 'ActiveSetFailed', self.active_set_iter + self.active_set_single_iter

    def _kkt_verified(self, w, s, y, rho2, lam, alpha) -> bool:
        """The IPM's ``Solved`` test on (w, z) with z = (lam; alpha; -alpha y): feasibility, stationarity, gap."""
        if lam.min(initial=0.0) < -1e-9 * (1.0 + np.abs(lam).max(initial=0.0)) or alpha.min(initial=0.0) < -1e-9 * (
                1.0 + alpha.max(initial=0.0)):
            return False
        lam, alpha = np.maximum(lam, 0.0), np.maximum(alpha, 0.0)
        ml, nc, q, hv = self.ml, self.nc, self.q, self.hvec
        z = np.empty(self.m)
        z[:ml], z[ml:nc], z[nc:] = lam, alpha, (-alpha * y).ravel()
        Px = (self.Pm @ w.reshape(self.n, self.hw, 3)).ravel()
        Gtz = self.G.rmv(z)
        viol = max(-float(s.min(initial=0.0)), float(np.sqrt(rho2.max(initial=0.0))) - 1.0, 0.0)
        pr_rel = viol / (1.0 + _inf(hv))
        du_rel = _inf(Px + Gtz + q) / (1.0 + max(_inf(q), _inf(Px), _inf(Gtz)))
        xPx, qx, hz = float(w @ Px), float(q @ w), float(hv @ z)
        pobj, dobj = 0.5 * xPx + qx, -0.5 * xPx - hz
        gap = abs(pobj - dobj)
        gap = min(gap, gap / max(1.0, min(abs(pobj), abs(dobj))))
        return pr_rel <= self.tol_feas and du_rel <= self.tol_feas and gap <= self.tol_gap

    def _trivial(self):
        """H' = 0 (H = 1 with terminal rest): the inputs are fixed, only feasibility is left to check."""
        ok = bool(np.all(_min_eig(self.hvec, self.ml, self.nc) >= -1e-9))
        return (np.zeros(0), 'Solved', 0) if ok else (None, 'PrimalInfeasible', 0)

    def _certificate(self, z, hz, Gtz) -> bool:
        """True when z proves primal infeasibility: z in K* and ``h'z + X ||G'z|| < 0`` (X bounds ||w||)."""
        bound = 1.01 * self.x_bound * math.sqrt(float(Gtz @ Gtz)) + 1e-12 * float(np.abs(self.hvec) @ np.abs(z))
        return hz + bound < 0 and bool(np.all(_min_eig(z, self.ml, self.nc) >= 0))

    def _start(self, guess):
        """Initial (x, [s; z], tau, kappa).

        Cold: ``(P + G'G) x = G'h - q``, ``s = h - G x``, ``z = -s``, each shifted into the cone
        (Clarabel's choice). Warm (``guess`` given): x = guess, s = h - G x pushed inside by
        ``warm_margin`` per cone, and z = mu0 s^-1 (the Jordan inverse ``J s / det s``), so that
        s o z = mu0 e: a point on the central path.
        """
        ml, nc, nq, m = self.ml, self.nc, self.nq, self.m
        G, hv = self.G, self.hvec
        SZ = np.empty((2, m))
        if guess is None:
            B6 = np.zeros((6, nq))
            B6[_DIAG6] = 1.0
            c = self._factor(np.ones(ml), B6)
            if c is None:
                return None
            x = dpotrs(c, self.G.rmv(hv) - self.q, lower=1)[0]
            SZ[0] = hv - G.mv(x)
            SZ[1] = -SZ[0]
            _shift(SZ[0], ml, nc)
            _shift(SZ[1], ml, nc)
            return x, SZ, 1.0, 1.0
        x = guess.copy()
        mu0, dl = self.warm_mu, self.warm_margin
        s = SZ[0]
        s[:] = hv - G.mv(x)
        s0, s1 = s[:nc], s[nc:].reshape(3, nq)
        nr = np.zeros(nc)
        nr[ml:] = np.sqrt(np.sum(s1 * s1, axis=0))
        np.maximum(s0, nr + dl, out=s0)
        det = (s0 - nr) * (s0 + nr)
        SZ[1, :nc] = (mu0 / det) * s0
        SZ[1, nc:] = (s1 * (-mu0 / det[ml:])).ravel()
        return x, SZ, 1.0, mu0

    def _ipm(self, guess):
        """Homogeneous self-dual interior point; returns (w flat or None, status, iterations).

        Cone vectors are stored "ragged structure of arrays": ``v[:nc]`` holds the first
        component of every cone (orthant rows first, then the SOCs), ``v[nc:]`` reshaped
        (3, nq) the other three components of the SOCs. An orthant row behaves exactly like a
        cone (s, 0, 0, 0), so one formula serves both (its vector part is simply absent). Slacks
        and duals are stacked, ``SZ = [s; z]`` (2, m), so that the scaling and step-length
        computations run once for both.

        Each direction solves the augmented system ``[P G'; G -W^2] [dx; dz] = [r1; r2]`` through
        the Cholesky factor of ``P + G'W^-2 G``; once W^-2 spans many orders of magnitude (late
        iterations) its solution is refined against the augmented system itself, whose
        residuals involve W^2 only and stay accurate. The slack step is taken from the primal
        row, ``ds = -eta r_z - G dx + h dtau``, so the primal residual shrinks exactly by
        ``1 - alpha eta``.
        """
        ml, nq, nc, m, nx = self.ml, self.nq, self.nc, self.m, self.nx
        G, q, hv = self.G, self.q, self.hvec
        Pm, shp = self.Pm, (self.n, self.hw, 3)
        start = self._start(guess)
        if start is None:
            return None, 'NumericalError', 0
        x, SZ, tau, kappa = start
        V0, V1 = SZ[:, :nc], SZ[:, nc:].reshape(2, 3, nq)
        hnorm, qnorm = _inf(hv), _inf(q)
        best, status, it = None, 'MaxIterations', 0
        B6 = np.empty((6, nq))
        sc = _Scaling(ml, nq)
        for it in range(self.max_iter + 1):
            s, z = SZ
            # -- residuals and termination
            Gx = G.mv(x)
            Px = (Pm @ x.reshape(shp)).ravel()
            Gtz = G.rmv(z)
            xPx, qx, hz = float(x @ Px), float(q @ x), float(hv @ z)
            rx = Px + Gtz
            rx += q * tau
            rz = Gx + s
            rz -= hv * tau
            rtau = qx + hz + xPx / tau + kappa
            pobj = (0.5 * xPx / tau + qx) / tau
            dobj = (-0.5 * xPx / tau - hz) / tau
            gap = abs(pobj - dobj)
            gap = min(gap, gap / max(1.0, min(abs(pobj), abs(dobj))))
            if gap <= self.tol_gap_red:
                pr_rel = _inf(rz) / (tau + max(tau * hnorm, _inf(Gx), _inf(s)))
                du_rel = _inf(rx) / (tau + max(tau * qnorm, _inf(Px), _inf(Gtz)))
                if pr_rel <= self.tol_feas and du_rel <= self.tol_feas and gap <= self.tol_gap:
                    self._duals = (z[:ml] / tau, z[ml:nc] / tau)     # for the active-set warm start
                    return x / tau, 'Solved', it
                if pr_rel <= self.tol_feas_red and du_rel <= self.tol_feas_red:
                    score = max(pr_rel, du_rel, gap)
                    if best is None or score < best[0]:
                        best = (score, x / tau)
            if hz < 0 and self._certificate(z, hz, Gtz):
                return None, 'PrimalInfeasible', it
            if self._accept is not None and it >= 2 and self._accept(self.T @ (x / tau).reshape(shp) + self.c):
                return x / tau, 'Accepted', it
            if it == self.max_iter:
                break
            # -- Nesterov-Todd scaling
            det2 = V0 * V0                                      # (2, nc): s'Js, z'Jz
            det2[:, ml:] -= np.add.reduce(V1 * V1, axis=1)
            if det2.min() <= 0 or not (tau > 0 and kappa > 0):
                status = 'NumericalError'
                break
            sc.update(V0, V1, det2)
            lam = sc.wmul(z, False)
            lam0, lam1 = lam[:nc], lam[nc:].reshape(3, nq)
            mu = (float(s @ z) + tau * kappa) / (nc + 1)
            # Newton matrix: orthant W^-2 = z/s; SOC lower-right 3 x 3 block of W^-2 = (I + 2 w1 w1') / eta^2
            w1 = sc.w1
            np.multiply(w1[_SYM_A], w1[_SYM_B], out=B6)
            B6 *= 2.0
            B6[_DIAG6] += 1.0
            B6 *= sc.ieta2[ml:]
            c = self._factor(sc.ieta2[:ml], B6)
            if c is None:
                status = 'NumericalError'
                break
            # iterative refinement once the expected error of the reduced solve, ~ eps max(W^-2) |G|^2,
            # is no longer small against the dual residual (late iterations)
            refine = _REFINE_EPS * sc.max_winv2() > _REFINE_FRAC * _inf(rx) / tau

            # tau direction (rhs [-q; h]) and predictor (d_s = lam o lam, so W (lam \ d_s) = s) in one solve
            r1 = np.empty((2, nx))
            np.negative(q, out=r1[0])
            np.negative(rx, out=r1[1])
            r2 = np.empty((2, m))
            r2[0] = hv
            np.subtract(s, rz, out=r2[1])
            dx, dz, gdx = self._kkt(c, sc, r1, r2, refine)
            dx1, dz1, gdx1 = dx[0], dz[0], gdx[0]
            den = float(q @ dx1 + hv @ dz1 + (2.0 / tau) * (Px @ dx1)) - xPx / tau ** 2 - kappa / tau
            tk = (tau, kappa, rtau, den, Px)

            aff = self._direction(tk, 1.0, tau * kappa, dx[1], dz[1], gdx[1], dx1, dz1, gdx1, rz)
            sigma = (1.0 - min(1.0, _max_step(SZ, V0, V1, det2, tau, kappa, aff, ml, nc, nq))) ** 3
            # corrector: d_s = lam o lam + (W^-1 ds_a) o (W dz_a) - sigma mu e; W (lam \ d_s) = s + W (lam \ rest)
            _, dSZa, dtau_a, dkap_a = aff
            smu = sigma * mu
            a = sc.wmul(dSZa[0], True)
            b = sc.wmul(dSZa[1], False)
            a0, a1, b0, b1 = a[:nc], a[nc:].reshape(3, nq), b[:nc], b[nc:].reshape(3, nq)
            t = np.empty(m)
            t0, t1 = t[:nc], t[nc:].reshape(3, nq)
            np.multiply(a0, b0, out=t0)                         # Jordan product a o b ...
            t0[ml:] += np.add.reduce(a1 * b1, axis=0)
            t0 -= smu                                           # ... minus sigma mu e
            np.multiply(a1, b0[ml:], out=t1)
            t1 += b1 * a0[ml:]
            y0 = lam0 * t0                                      # lam \ t
            y0[ml:] -= np.add.reduce(lam1 * t1, axis=0)
            y0 /= sc.det_lam
            t1 -= y0[ml:] * lam1
            t1 /= lam0[ml:]
            t0[:] = y0
            wds = sc.wmul(t, False)
            wds += s
            dkap = tau * kappa + dtau_a * dkap_a - smu
            er = 1.0 - sigma
            dx2, dz2, gdx2 = self._kkt(c, sc, (-er * rx)[None], (wds - er * rz)[None], refine)
            step = self._direction(tk, er, dkap, dx2[0], dz2[0], gdx2[0], dx1, dz1, gdx1, rz)
            alpha = min(1.0, _STEP_FRACTION * _max_step(SZ, V0, V1, det2, tau, kappa, step, ml, nc, nq))
            if not np.isfinite(alpha) or alpha < 1e-12:
                status = 'InsufficientProgress'
                break
            ddx, dSZ, dtau, dkappa = step
            x += alpha * ddx
            dSZ *= alpha
            SZ += dSZ
            tau += alpha * dtau
            kappa += alpha * dkappa
        if best is not None:
            return best[1], 'AlmostSolved', it
        return None, status, it

    def _kkt(self, c, sc, r1, r2, refine):
        """Solve ``[P G'; G -W^2] [dx; dz] = [r1; r2]`` for r1 (k, nx), r2 (k, m); returns (dx, dz, G dx).

        Reduced system ``(P + G'W^-2 G) dx = r1 + G'W^-2 r2``, ``dz = W^-2 (G dx - r2)``; with
        ``refine`` up to three steps of iterative refinement on the augmented system.
        """
        G, Pm = self.G, self.Pm
        dx = dpotrs(c, (r1 + G.rmv(sc.wsq(r2, True))).T, lower=1)[0].T
        gdx = G.mv(dx)
        dz = sc.wsq(gdx - r2, True)
        if refine:
            rnorm = max(_inf(r1), _inf(r2), 1.0)
            for _ in range(_REFINE_STEPS):
                e1 = r1 - (Pm @ dx.reshape(-1, self.n, self.hw, 3)).reshape(dx.shape) - G.rmv(dz)
                e2 = r2 - gdx + sc.wsq(dz, False)
                if max(_inf(e1), _inf(e2)) <= 1e-14 * rnorm:
                    break
                ddx = dpotrs(c, (e1 + G.rmv(sc.wsq(e2, True))).T, lower=1)[0].T
                gddx = G.mv(ddx)
                dx += ddx
                gdx += gddx
                dz += sc.wsq(gddx - e2, True)
        return dx, dz, gdx

    def _direction(self, tk, eta_r, dkap, dx2, dz2, gdx2, dx1, dz1, gdx1, rz):
        """The tau step from the tau row, then the whole direction (dx, d[s; z] (2, m), dtau, dkappa).

        ``dtau = (-eta r_tau + d_kappa/tau - q'dx2 - h'dz2 - 2 x'P dx2 / tau) / den``; the slack
        step comes from the primal row: ``ds = -eta r_z - G dx + h dtau``.
        """
        tau, kappa, rtau, den, Px = tk
        q, hv = self.q, self.hvec
        dtau = (-eta_r * rtau + dkap / tau - float(q @ dx2 + hv @ dz2 + (2.0 / tau) * (Px @ dx2))) / den
        dSZ = np.empty((2, self.m))
        np.multiply(dz1, dtau, out=dSZ[1])
        dSZ[1] += dz2
        np.multiply(hv, dtau, out=dSZ[0])
        dSZ[0] -= gdx2
        dSZ[0] -= dtau * gdx1
        dSZ[0] -= eta_r * rz
        return dx2 + dtau * dx1, dSZ, dtau, -(dkap + kappa * dtau) / tau


class _Scaling:
    """Nesterov-Todd scaling of all cones, W = eta Wbar, ``Wbar = [[w0, w1'], [w1, I + w1 w1'/(1 + w0)]]``.

    With ``sbar = s/sqrt(s'Js)``, ``zbar = z/sqrt(z'Jz)``, ``2 gamma = sqrt(2 + 2 sbar'zbar)``:
    ``wbar = (sbar + J zbar) / (2 gamma)`` (w0^2 - |w1|^2 = 1), ``eta = (s'Js / z'Jz)^(1/4)``;
    then ``W z = W^-1 s = lambda``. On an orthant row this is ``W = sqrt(s/z)``.
    """

    def __init__(self, ml, nq):
        self.ml, self.nq, self.nc = ml, nq, ml + nq

    def update(self, V0, V1, det2):
        """Scaling for stacked first components V0 (2, nc), vector parts V1 (2, 3, nq), determinants det2."""
        ml = self.ml
        dets = np.sqrt(det2)
        B0 = V0 / dets
        B1 = V1 / dets[:, None, ml:]
        g2 = B0[0] * B0[1]
        g2[ml:] += np.add.reduce(B1[0] * B1[1], axis=0)
        g2 = np.sqrt(2.0 + 2.0 * g2)                            # 2 gamma
        self.w0 = w0 = (B0[0] + B0[1]) / g2
        self.w1 = (B1[0] - B1[1]) / g2[ml:]
        self.eta = eta = np.sqrt(dets[0] / dets[1])
        self.ieta = 1.0 / eta
        self.f = 1.0 / (1.0 + w0[ml:])
        self.eta_q, self.ieta_q = eta[ml:], self.ieta[ml:]
        self.ieta2 = self.ieta * self.ieta
        self.eta2 = eta * eta
        self.det_lam = dets[0] * dets[1]                        # det(lambda) = sqrt(det s det z)

    def max_winv2(self) -> float:
        """Upper bound of the largest eigenvalue of W^-2 over all cones, max eta^-2 (w0 + |w1|)^2 <= 4 eta^-2 w0^2."""
        return 4.0 * float((self.ieta2 * self.w0 * self.w0).max())

    def wmul(self, v, inv):
        """W v (``inv``: W^-1 v) for cone vectors v (..., m)."""
        nc, ml, nq = self.nc, self.ml, self.nq
        w0, w1 = self.w0, self.w1
        v0, v1 = v[..., :nc], v[..., nc:].reshape(v.shape[:-1] + (3, nq))
        d = np.add.reduce(w1 * v1, axis=-2)
        out = np.empty_like(v)
        o0, o1 = out[..., :nc], out[..., nc:].reshape(v1.shape)
        np.multiply(w0, v0, out=o0)
        if inv:                                                 # Wbar^-1 = J Wbar J
            o0[..., ml:] -= d
            o0 *= self.ieta
            np.multiply((d * self.f - v0[..., ml:])[..., None, :], w1, out=o1)
            o1 += v1
            o1 *= self.ieta_q
        else:
            o0[..., ml:] += d
            o0 *= self.eta
            np.multiply((d * self.f + v0[..., ml:])[..., None, :], w1, out=o1)
            o1 += v1
            o1 *= self.eta_q
        return out

    def wsq(self, v, inv):
        """W^2 v = eta^2 (2 w (w'v) - J v) (``inv``: W^-2 v = eta^-2 (2 Jw ((Jw)'v) - J v))."""
        nc, ml, nq = self.nc, self.ml, self.nq
        w0, w1 = self.w0, self.w1
        v0, v1 = v[..., :nc], v[..., nc:].reshape(v.shape[:-1] + (3, nq))
        d = w0 * v0
        if inv:
            d[..., ml:] -= np.add.reduce(w1 * v1, axis=-2)
            scl = self.ieta2
        else:
            d[..., ml:] += np.add.reduce(w1 * v1, axis=-2)
            scl = self.eta2
        d *= 2.0
        out = np.empty_like(v)
        o0, o1 = out[..., :nc], out[..., nc:].reshape(v1.shape)
        np.multiply(d, w0, out=o0)
        o0 -= v0
        o0 *= scl
        np.multiply(d[..., None, ml:], w1, out=o1)
        if inv:
            np.subtract(v1, o1, out=o1)
        else:
            o1 += v1
        o1 *= scl[ml:]
        return out


def _max_step(SZ, V0, V1, det2, tau, kappa, d, ml, nc, nq):
    """Largest alpha keeping s, z, tau, kappa in their cones along direction d.

    det(s + alpha d) = c + 2 b alpha + a alpha^2 (c = det s > 0) vanishes at beta = 1/alpha with
    c beta^2 + 2 b beta + a = 0; the first crossing is the largest root
    beta = (sqrt(b^2 - a c) - b) / c. Without real roots (b^2 < a c) the cone is never left. An
    orthant row has b^2 = a c exactly, hence the relative tolerance.
    """
    _, dSZ, dtau, dkappa = d
    beta = max(0.0, -dtau / tau, -dkappa / kappa)
    D0, D1 = dSZ[:, :nc], dSZ[:, nc:].reshape(2, 3, nq)
    a_ = D0 * D0
    a_[:, ml:] -= np.add.reduce(D1 * D1, axis=1)
    b_ = V0 * D0
    b_[:, ml:] -= np.add.reduce(V1 * D1, axis=1)
    bb = b_ * b_
    disc = bb - a_ * det2
    root = np.sqrt(np.abs(disc))
    root -= b_
    root /= det2
    root[disc < -1e-12 * bb] = 0.0
    beta = max(beta, float(root.max()))
    return 1.0 / beta if beta > 0 else np.inf


def _min_eig(v, ml, nc):
    """Smallest eigenvalue v0 - ||v1|| of every cone of a cone vector (orthant rows: v0)."""
    e = v[:nc].copy()
    e[ml:] -= np.sqrt(np.sum(v[nc:].reshape(3, -1) ** 2, axis=0))
    return e


def _shift(v, ml, nc):
    """Shift a cone vector into the interior in place: add (1 + t) e when its min eigenvalue -t >= -1e-8 (CVXOPT)."""
    t = -float(_min_eig(v, ml, nc).min())
    if t >= -1e-8 * max(_inf(v), 1.0):
        v[:nc] += 1.0 + t
