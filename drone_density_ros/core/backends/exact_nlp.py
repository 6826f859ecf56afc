"""The ``exact`` MPC back-end: the nonconvex joint problem of Section 3.2, CasADi + IPOPT.

Multiple-shooting form, the same layout as :mod:`.qp.clarabel_reference`: per drone k and step
h = 0..H-1 the variables are u_k(h), p_k(h+1), v_k(h+1) [m/s^2, m, m/s]. The problem is

    min  sum_k sum_{h=1..H} q_position ||p_k(h) - g_k||^2 + q_velocity ||v_k(h)||^2
         + sum_{h=0..H-1} r_input ||u_k(h)||^2 + q_terminal ||p_k(H) - g_k||^2

subject to

* the exact double integrator p+ = p + dt v + dt^2/2 u, v+ = v + dt u (equality rows);
* separation ||p_k(h) - p_l(h)||^2 >= (r_k + r_l + SEP_MARGIN_M)^2, h = 1..H, for *every*
  pair; a pruned pair is switched off by setting its lower bound to -inf, so the NLP and
  its sparsity are built once and never change;
* ||u_k(h)||^2 <= u_max^2 and ||v_k(h+1)||^2 <= v_max^2 (2-norms, squared so they are smooth);
* the airspace: a box as simple bounds lo + r <= p <= hi - r on the position variables; a
  sphere as ||p - c||^2 <= (R - r)^2 plus the (redundant) bounds c -/+ (R - r);
* optionally terminal rest v_k(H) = 0 (fixed variable bounds).

Initial states, goals and the per-pair tie-break weights (below) are CasADi parameters. The
NLP is built once (SX, ``expand``), IPOPT (MUMPS) solves it every tick from the controller's
warm start (the shifted previous plan, rolled out to give p and v), and the multipliers of the
previous successful solve, shifted by one step like the plan, are passed as ``lam_x0`` /
``lam_g0`` with IPOPT's warm-start options; a warm solve that fails is retried cold once.

Tie-break. The exact problem is rotation invariant about the line joining two drones, and
in a head-on swap the closed loop of the exact MPC settles onto the symmetric standstill
(the drones pressed together, each pushing toward a goal behind the other). That standstill
is unstable, but so weakly at H = 5 that the deadlock detector fires first. The optimum of
each horizon problem there is unique, so perturbing the *warm start* (the controller's
nudge) does not change the solution. The fix is to perturb the problem, and only where it
matters: for each pair whose warm-start plan comes within ``bias_gate_m`` of contact, the
cost gets ``-symmetry_bias * w_kl . (p_k(h) - p_l(h))`` summed over h. Here w_kl is a fixed,
seeded unit direction, the same tie-break as the tilted normals of the ``fast`` back-end.
This is equivalent to moving the two goals by +/- symmetry_bias / (2 q_position) along w_kl
while the pair is in contact (0.04 m with the defaults). With ``symmetry_bias = 0`` the
back-end solves the paper's problem exactly.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..prediction import rollout
from ..problem import MPCProblem
from ..qp.solution import DOMAIN_MARGIN_M, SEP_MARGIN_M, QPSolution

__all__ = ['ExactNLP', 'QPSolution', 'IPOPT_OPTIONS', 'WARM_START_OPTIONS']

IPOPT_OPTIONS = {
    'print_level': 0,
    'sb': 'yes',
    'max_iter': 200,
    'tol': 1e-8,
}
"""IPOPT options of every solve; ``ExactNLP(..., ipopt_options=...)`` adds to or overrides them."""

WARM_START_OPTIONS = {
    'warm_start_init_point': 'yes',
    'warm_start_bound_push': 1e-4,
    'warm_start_slack_bound_push': 1e-4,
    'warm_start_mult_bound_push': 1e-4,
    'mu_init': 1e-4,
}
"""Extra IPOPT options of the solves that start from the previous multipliers."""

_SUCCESS = ('Solve_Succeeded', 'Solved_To_Acceptable_Level')


class ExactNLP:
    """The nonconvex joint MPC of one :class:`~.problem.MPCProblem`, CasADi + IPOPT.

    Parameters
    ----------
    problem : MPCProblem
        Drones (radii [m]), airspace, horizon H [steps], dt [s], limits, weights and terminal rest.
    symmetry_bias : float
        Weight of the tie-break term for pairs near contact [cost units per m]; 0 gives the
        paper's problem exactly (see the module docstring).
    bias_gate_m : float
        The tie-break acts on a kept pair when its warm-start plan comes within this
        distance of r_k + r_l [m].
    seed : int
        Seed of the tie-break directions.
    warm_start_multipliers : bool
        Start IPOPT from the previous solve's multipliers (shifted by one step).
    ipopt_options : dict, optional
        Extra IPOPT options (names without the ``ipopt.`` prefix).

    Attributes
    ----------
    pairs : array (P, 2)
        All pairs i < j in ``numpy.triu_indices`` order, the NLP's separation rows.
    last_stats : dict
        CasADi's statistics of the last IPOPT call.
    """

    def __init__(self, problem: MPCProblem, *, symmetry_bias: float = 0.5, bias_gate_m: float = 0.1, seed: int = 0,
                 warm_start_multipliers: bool = True, ipopt_options: dict | None = None):
        self.problem = problem
        self.n, self.h = problem.n, problem.horizon
        self.symmetry_bias = float(symmetry_bias)
        self.bias_gate_m = float(bias_gate_m)
        self.warm_start_multipliers = bool(warm_start_multipliers)
        self.nz = self.n * self.h * 9
        i, j = np.triu_indices(self.n, 1)
        self.pairs = np.stack([i, j], axis=1)
        self._need = problem.pair_need(np.stack([i, j], axis=1)) + SEP_MARGIN_M
        w = np.random.default_rng(seed).normal(size=(len(i), 3))
        self._bias_dirs = w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-12)
        opts = dict(IPOPT_OPTIONS)
        opts.update(ipopt_options or {})
        self._build(opts)
        self._lam = None          # (lam_x, lam_g) of the last successful solve
        self.last_stats: dict = {}

    # -- construction --------------------------------------------------------------------------------
    def _build(self, ipopt_opts: dict):
        prob = self.problem
        n, H, dt = self.n, self.h, prob.dt
        qp, qv, r, qt = prob.weights
        npair = len(self.pairs)
        z = ca.SX.sym('z', self.nz)
        par = ca.SX.sym('par', 12 * n + npair)              # x0 (N*6), goals (N*3), tie-break weight per pair,
        #                                                     input reference (N*3)
        Z = ca.reshape(z, 9, n * H)                          # column k*H + h = [u(h); p(h+1); v(h+1)]
        cost = 0
        dyn, unorm, vnorm, sph, sep = [], [], [], [], []
        pos = [[None] * H for _ in range(n)]
        centre = ca.DM(prob.domain.center) if prob.domain.kind == 'sphere' else None
        for k in range(n):
            p_prev, v_prev = par[6 * k:6 * k + 3], par[6 * k + 3:6 * k + 6]
            goal = par[6 * n + 3 * k:6 * n + 3 * k + 3]
            uref = par[9 * n + npair + 3 * k:9 * n + npair + 3 * k + 3]
            for h in range(H):
                col = Z[:, k * H + h]
                u, p, v = col[0:3], col[3:6], col[6:9]
                pos[k][h] = p
                dyn.append(p - p_prev - dt * v_prev - 0.5 * dt * dt * u)
                dyn.append(v - v_prev - dt * u)
                wp = qp + (qt if h == H - 1 else 0.0)
                cost += wp * ca.sumsqr(p - goal) + qv * ca.sumsqr(v) + r * ca.sumsqr(u - uref if h == 0 else u)
                unorm.append(ca.sumsqr(u))
                vnorm.append(ca.sumsqr(v))
                if centre is not None:
                    sph.append(ca.sumsqr(p - centre))
                p_prev, v_prev = p, v
        for q, (a, b) in enumerate(self.pairs):
            wdir = ca.DM(self._bias_dirs[q])
            for h in range(H):
                d = pos[a][h] - pos[b][h]
                sep.append(ca.sumsqr(d))
                cost -= par[9 * n + q] * ca.dot(wdir, d)
        blocks = [ca.vertcat(*dyn), ca.vertcat(*unorm), ca.vertcat(*vnorm)]
        if sph:
            blocks.append(ca.vertcat(*sph))
        if sep:
            blocks.append(ca.vertcat(*sep))
        g = ca.vertcat(*blocks)
        self.ng = int(g.numel())
        nH = n * H
        # Rows of g: dynamics (6 per drone and step), ||u||^2, ||v||^2, [sphere], separation (pair-major).
        self._rows = {'dyn': np.arange(6 * nH), 'u': 6 * nH + np.arange(nH), 'v': 7 * nH + np.arange(nH)}
        off = 8 * nH
        if sph:
            self._rows['sphere'] = off + np.arange(nH)
            off += nH
        self._rows['sep'] = off + np.arange(npair * H)
        lbg = np.full(self.ng, -np.inf)
        ubg = np.full(self.ng, np.inf)
        lbg[self._rows['dyn']] = ubg[self._rows['dyn']] = 0.0
        ubg[self._rows['u']] = prob.u_max ** 2
        ubg[self._rows['v']] = prob.v_max ** 2
        lbx = np.full((n, H, 9), -np.inf)
        ubx = np.full((n, H, 9), np.inf)
        if prob.domain.kind == 'sphere':
            reach = np.maximum(prob.domain.radius - prob.planning_radii - DOMAIN_MARGIN_M, 0.0)
            ubg[self._rows['sphere']] = np.repeat(reach ** 2, H)
            lo_p = prob.domain.center - reach[:, None, None]
            hi_p = prob.domain.center + reach[:, None, None]
        else:
            lo, hi = prob.domain.bounding_box
            rr = prob.planning_radii[:, None, None] + DOMAIN_MARGIN_M
            lo_p, hi_p = lo + rr, hi - rr
        lbx[:, :, 3:6] = np.broadcast_to(lo_p, (n, H, 3))
        ubx[:, :, 3:6] = np.broadcast_to(hi_p, (n, H, 3))
        if prob.terminal_rest:
            lbx[:, H - 1, 6:9] = ubx[:, H - 1, 6:9] = 0.0
        self._lbg, self._ubg = lbg, ubg
        self._lbx, self._ubx = lbx.ravel(), ubx.ravel()
        nlp = {'x': z, 'p': par, 'f': cost, 'g': g}
        base = {'expand': True, 'print_time': False, 'error_on_fail': False}
        cold = {**base, **{'ipopt.' + key: val for key, val in ipopt_opts.items()}}
        self._solver_cold = ca.nlpsol('exact_mpc', 'ipopt', nlp, cold)
        self._solver_warm = None
        if self.warm_start_multipliers:
            warm = {**cold, **{'ipopt.' + key: val for key, val in WARM_START_OPTIONS.items()}}
            self._solver_warm = ca.nlpsol('exact_mpc_warm', 'ipopt', nlp, warm)

    # -- helpers -------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the multipliers of the previous solve (the next solve starts cold)."""
        self._lam = None

    def initial_point(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Primal start z (N*H*9,) for states (N, 6) and inputs (N, H, 3): the inputs and their exact roll-out."""
        traj = rollout(states, inputs, self.problem.dt)
        z = np.empty((self.n, self.h, 9))
        z[:, :, 0:3] = inputs
        z[:, :, 3:9] = traj[:, 1:]
        return z.ravel()

    def bias_weights(self, z0: np.ndarray, kept: np.ndarray) -> np.ndarray:
        """Tie-break weight per pair (P,): ``symmetry_bias`` for kept pairs within ``bias_gate_m`` of contact in z0."""
        bias = np.zeros(len(self.pairs))
        if self.symmetry_bias <= 0 or not kept.any():
            return bias
        pos = z0.reshape(self.n, self.h, 9)[:, :, 3:6]
        idx = np.flatnonzero(kept)
        kp = self.pairs[idx]
        gap = np.linalg.norm(pos[kp[:, 0]] - pos[kp[:, 1]], axis=-1).min(axis=1) - self._need[idx]
        bias[idx[gap <= self.bias_gate_m]] = self.symmetry_bias
        return bias

    def _shifted_multipliers(self, kept: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The previous multipliers moved one step earlier (last step repeated); zero for pairs not kept."""
        lam_x, lam_g = self._lam
        n, H = self.n, self.h
        lx = lam_x.reshape(n, H, 9).copy()
        lx[:, :-1] = lx[:, 1:]
        if self.problem.terminal_rest and H > 1:
            lx[:, H - 2, 6:9] = 0.0          # v(H)'s fixing multiplier does not carry over to v(H-1)
        lg = lam_g.copy()
        for name, width in (('dyn', 6), ('u', 1), ('v', 1), ('sphere', 1)):
            if name in self._rows:
                blk = lg[self._rows[name]].reshape(n, H, width)
                blk[:, :-1] = blk[:, 1:]
                lg[self._rows[name]] = blk.ravel()
        if len(self.pairs):
            blk = lg[self._rows['sep']].reshape(len(self.pairs), H)
            blk[:, :-1] = blk[:, 1:]
            blk[~kept] = 0.0
            lg[self._rows['sep']] = blk.ravel()
        return lx.ravel(), lg

    # -- the solve -----------------------------------------------------------------------------------
    def solve(self, states: np.ndarray, goals: np.ndarray, guess_inputs: np.ndarray, pairs_all: np.ndarray,
              pair_idx: np.ndarray, need: np.ndarray | None = None,
              input_reference: np.ndarray | None = None) -> QPSolution:
        """Solve from states (N, 6) toward goals (N, 3), warm-started from ``guess_inputs`` (N, H, 3).

        ``pairs_all`` (P, 2) must be all pairs i < j in ``numpy.triu_indices`` order (the rows
        the NLP was built with); ``pair_idx`` indexes the pairs whose separation is enforced;
        ``need`` (P,) replaces their required distances [m] (default r_k + r_l + the problem's
        separation margin); ``input_reference`` (N, 3) [m/s^2] what the first step's input cost pulls toward (default 0).
        Returns a :class:`~.qp.solution.QPSolution`: ``status`` is IPOPT's return status,
        ``iterations`` counts every IPOPT iteration of this call (a cold retry included),
        ``inputs`` is IPOPT's last point whenever it is finite (the controller verifies it
        against the true constraints), ``active_separation`` lists the kept (k, l, h) whose
        distance is within 1e-6 m of r_k + r_l + SEP_MARGIN_M.
        """
        t0 = time.perf_counter()
        x0 = np.asarray(states, float).reshape(self.n, 6)
        goal = np.asarray(goals, float).reshape(self.n, 3)
        guess = np.asarray(guess_inputs, float).reshape(self.n, self.h, 3)
        pairs_all = np.asarray(pairs_all, int).reshape(-1, 2)
        if pairs_all.shape != self.pairs.shape or np.any(pairs_all != self.pairs):
            raise ValueError('pairs_all: expected all pairs i < j in numpy.triu_indices order, as the NLP was built')
        kept = np.zeros(len(self.pairs), bool)
        kept[np.asarray(pair_idx, int).reshape(-1)] = True
        row_need = self._need if need is None else np.asarray(need, float).reshape(len(self.pairs)) + SEP_MARGIN_M
        lbg = self._lbg.copy()
        if len(self.pairs):
            lbg[self._rows['sep']] = np.repeat(np.where(kept, row_need ** 2, -np.inf), self.h)
        z0 = self.initial_point(x0, guess)
        uref = np.zeros(3 * self.n) if input_reference is None else np.asarray(input_reference, float).ravel()
        args = {'x0': z0, 'p': np.concatenate([x0.ravel(), goal.ravel(), self.bias_weights(z0, kept), uref]),
                'lbx': self._lbx, 'ubx': self._ubx, 'lbg': lbg, 'ubg': self._ubg}
        iters = 0
        if self._solver_warm is not None and self._lam is not None:
            lam_x0, lam_g0 = self._shifted_multipliers(kept)
            res, status, it = self._call(self._solver_warm, dict(args, lam_x0=lam_x0, lam_g0=lam_g0))
            iters += it
            if status not in _SUCCESS:
                res, status, it = self._call(self._solver_cold, args)
                iters += it
        else:
            res, status, it = self._call(self._solver_cold, args)
            iters += it
        z = np.asarray(res['x'], float).reshape(-1)
        inputs, active = None, []
        if z.size == self.nz and np.all(np.isfinite(z)):
            inputs = z.reshape(self.n, self.h, 9)[:, :, 0:3].copy()
            if kept.any():
                idx = np.flatnonzero(kept)
                kp = self.pairs[idx]
                pos = rollout(x0, inputs, self.problem.dt)[:, 1:, :3]
                slack = np.linalg.norm(pos[kp[:, 0]] - pos[kp[:, 1]], axis=-1) - row_need[idx][:, None]
                active = [(int(kp[q, 0]), int(kp[q, 1]), int(h) + 1) for q, h in np.argwhere(slack < 1e-6)]
        if status in _SUCCESS and inputs is not None:
            self._lam = (np.asarray(res['lam_x'], float).reshape(-1), np.asarray(res['lam_g'], float).reshape(-1))
        else:
            self._lam = None
        return QPSolution(inputs, status, iters, time.perf_counter() - t0, active)

    def _call(self, solver, args):
        res = solver(**args)
        self.last_stats = dict(solver.stats())
        return res, str(self.last_stats.get('return_status', 'unknown')), int(self.last_stats.get('iter_count', 0))
