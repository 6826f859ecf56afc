"""Experiment ``horizon-sweep``: the setting of Figures 2 and 3 (Section 5.3.1).

Domains of volume about 125 m^3 -- the cube [0,5]^3 and the sphere of radius 3.1 m centred
at the origin --, safety radii r_s in {1.0, 1.5} m, v_max in {2.5, 3.0, 3.5} m/s, u_max in
{3.0, 5.0} m/s^2, N = 2..8 drones, a range of horizons H, several seeds; antipodal swaps
(generator seed = MPC symmetry-break seed = run seed). Combinations the generator cannot
place are probed once per (domain, r, N, seed) and recorded as ``not_placeable``; they are
never simulated and never count as a failure of the controller.

Report folder: ``runs.csv`` (one row per run, placeable or not), ``summary.md``,
``findings.md``, ``fig2_horizon_sweep.png`` (Figure 2 layout: heatmaps over H x N),
per-domain variants ``fig2_<domain>_r<r>.png`` when the sweep has more than one,
``fig3_time_jerk_vs_horizon.png`` (Figure 3 layout).

``--controllers mpc,coordinated`` runs the whole plan once per controller (:mod:`.controllers`: the
MPC alone, the MPC under the coordination layer); the report then has a section per controller,
the figures of the second one carry its name (``fig2_horizon_sweep_coordinated.png``), and
``findings.md`` ends with the comparison: failed runs (deadlock, time limit, infeasible) per
controller, the runs one resolves and the other does not, and every run still failing under the
layer with its reason.
"""

from __future__ import annotations

import re
import statistics
from dataclasses import dataclass
from pathlib import Path

from ..core import bounds as B
from ..core.domain import domain_from_dict
from . import paper
from .aggregate import (cell_count, cell_stat, cell_success, controller_failures, grid, group_by, reached, simulated,
                        success, success_text)
from .controllers import DEFAULT_CONTROLLERS, layer_text, with_controller
from .report import fmt, load_runs, md_table, median, outcome_sentence, write_csv, write_text
from .session import ExperimentOptions, open_session
from .spec import RunSpec, scenario_spec, spread_subset
from .worker import NOT_PLACEABLE, RESULT_FIELDS

__all__ = ['NAME', 'DESCRIPTION', 'SweepPlan', 'make_plan', 'COLUMNS', 'FULL_HORIZONS', 'run']

NAME = 'horizon-sweep'
DESCRIPTION = 'Figures 2-3: success, time, distances and jerk over horizon H and drone count N'

DOMAINS = {
    '[0,5]^3': {'type': 'cube', 'side': 5.0},
    'sphere R=3.1': {'type': 'sphere', 'radius': 3.1, 'centre': [0.0, 0.0, 0.0]},
}
"""The two 125 m^3 airspaces of Section 5.3.1 (label -> YAML form)."""

FULL_HORIZONS = (1, 2, 3, 4, 5, 6, 8, 10)
"""Horizons of the full sweep [steps]: Figure 3 spans 1..20; this subset keeps the full sweep
feasible on 2 cores (see the README for the measured runtime)."""

PARAM_COLUMNS = ('key', 'controller', 'domain', 'domain_type', 'radius_m', 'v_max_mps', 'u_max_mps2', 'horizon',
                 'n_drones', 'seed', 'time_limit_s', 'n_dyn_jam_tables', 'n_dyn_jam_definition2', 'headway_min_s', 'kappa')
COLUMNS = PARAM_COLUMNS + tuple(c for c in RESULT_FIELDS if c not in PARAM_COLUMNS)
"""Columns of ``runs.csv``."""


@dataclass(frozen=True)
class SweepPlan:
    """The grid of a sweep.

    Attributes
    ----------
    domains : tuple of str
        Labels of :data:`DOMAINS`.
    radii : tuple of float
        Safety radii r [m].
    v_max, u_max : tuple of float
        Speed [m/s] and acceleration [m/s^2] limits.
    counts : tuple of int
        Drone counts N.
    horizons : tuple of int
        Horizons H [steps].
    seeds : tuple of int
        Run seeds.
    time_limit_s : float
        Simulated-time limit of every run [s].
    """

    domains: tuple
    radii: tuple
    v_max: tuple
    u_max: tuple
    counts: tuple
    horizons: tuple
    seeds: tuple
    time_limit_s: float

    def describe(self) -> list[str]:
        """Markdown lines describing the plan."""
        return [f'- domains: {", ".join(self.domains)}; r_s in {list(self.radii)} m; v_max in {list(self.v_max)} m/s; '
                f'u_max in {list(self.u_max)} m/s^2',
                f'- N in {list(self.counts)}; H in {list(self.horizons)} (dt = 0.1 s); seeds {list(self.seeds)}; '
                f'antipodal swap; simulated time limit {self.time_limit_s:g} s; MPC fast, Qp = 6, Qv = 1, R = 1, '
                'no terminal condition']


def make_plan(quick: bool, seeds: int | None = None) -> SweepPlan:
    """The quick (CI) or the full plan; ``seeds`` overrides the number of seeds (quick 1, full 2)."""
    if quick:
        return SweepPlan(('[0,5]^3',), (1.0,), (2.5,), (3.0,), (2, 3), (3, 5), tuple(range(seeds or 1)), 30.0)
    return SweepPlan(tuple(DOMAINS), (1.0, 1.5), (2.5, 3.0, 3.5), (3.0, 5.0), tuple(range(2, 9)), FULL_HORIZONS,
                     tuple(range(seeds or 2)), 60.0)


SLUGS = {'[0,5]^3': 'cube5', 'sphere R=3.1': 'sphere3.1'}
"""File-name forms of the domain labels."""


def _slug(label: str) -> str:
    return SLUGS.get(label) or re.sub(r'[^a-z0-9.]+', '', label.lower())


def _specs(plan: SweepPlan, controllers=DEFAULT_CONTROLLERS) -> tuple[list[RunSpec], dict[tuple, RunSpec]]:
    """Simulation specs in plan order (the whole plan once per controller), and one placement probe per
    (domain, r, N, seed).
    """
    sims, probes = [], {}
    for label in plan.domains:
        dom = DOMAINS[label]
        volume = domain_from_dict(dom).volume
        for r in plan.radii:
            for n in plan.counts:
                for seed in plan.seeds:
                    pk = (label, r, n, seed)
                    probes[pk] = RunSpec('probe', scenario_spec(f'probe_{_slug(label)}_r{r:g}_n{n}_s{seed}', dom, n, r, 1.0,
                                                                1.0, seed, horizon=1), seed)
            for v in plan.v_max:
                for u in plan.u_max:
                    jam_t = B.dynamic_jamming_number_tables(volume, r, v, u)
                    jam_d = B.dynamic_jamming_number_definition2(volume, r, v, u)
                    h_min = B.headway_min(r, v, u)
                    for n in plan.counts:
                        for h in plan.horizons:
                            for seed in plan.seeds:
                                name = f'hs_{_slug(label)}_r{r:g}_v{v:g}_u{u:g}_n{n}_h{h}_s{seed}'
                                sc = scenario_spec(name, dom, n, r, v, u, seed, horizon=h, time_limit_s=plan.time_limit_s)
                                params = {'domain': label, 'domain_type': dom['type'], 'radius_m': r, 'v_max_mps': v,
                                          'u_max_mps2': u, 'horizon': h, 'n_drones': n, 'seed': seed,
                                          'time_limit_s': plan.time_limit_s, 'n_dyn_jam_tables': jam_t,
                                          'n_dyn_jam_definition2': jam_d, 'headway_min_s': h_min,
                                          'kappa': B.kappa(h, 0.1, r, v, u)}
                                for ctl in controllers:
                                    sims.append(RunSpec('simulate', with_controller(sc, ctl), seed,
                                                        {'controller': ctl, **params}))
    order = {c: i for i, c in enumerate(controllers)}
    sims.sort(key=lambda spec: order[spec.params['controller']])          # stable: plan order per controller
    return sims, probes


def run(options: ExperimentOptions) -> Path:
    """Run (or resume) the sweep and write the report folder; returns it."""
    plan = make_plan(options.quick, options.seeds)
    sims, probes = _specs(plan, tuple(options.extra.get('controllers', DEFAULT_CONTROLLERS)))
    out = Path(options.out)
    with open_session(options) as session:
        probe_keys = list(probes)
        probe_results = dict(zip(probe_keys, session.runner.run_all([probes[k] for k in probe_keys], track=False)))
        placeable = {k: res.get('outcome') != NOT_PLACEABLE for k, res in probe_results.items()}

        def pkey(spec):
            p = spec.params
            return (p['domain'], p['radius_m'], p['n_drones'], p['seed'])

        # --limit: an evenly spread subset of the plan's scenarios, each with every controller (pairs to compare)
        first = sims[0].params['controller'] if sims else None
        chosen = {_ident(s.params) for s in spread_subset([s for s in sims if placeable[pkey(s)]
                                                           and s.params['controller'] == first], options.limit)}
        todo = [s for s in sims if placeable[pkey(s)] and _ident(s.params) in chosen]
        results = {s.key: res for s, res in zip(todo, session.runner.run_all(todo)) if res is not None}
        session.notes.update(planned_simulations=sum(1 for s in sims if placeable[pkey(s)]),
                             not_placeable_runs=sum(1 for s in sims if not placeable[pkey(s)]))
    rows = []
    for spec in sims:
        if not placeable[pkey(spec)]:
            res = {'outcome': NOT_PLACEABLE, 'n_placed': 0, 'error': probe_results[pkey(spec)].get('error')}
        elif spec.key in results:
            res = results[spec.key]
        else:
            continue  # left out by --limit
        rows.append({'key': spec.key, **spec.params, **res})
    write_csv(out / 'runs.csv', rows, COLUMNS)
    write_report(out, plan)
    return out


def _ident(p: dict) -> tuple:
    """A run's coordinates in the plan without its controller (from its params or its row)."""
    return (p['domain'], p['radius_m'], p['v_max_mps'], p['u_max_mps2'], p['n_drones'], p['horizon'], p['seed'])


def write_report(out: Path, plan: SweepPlan) -> None:
    """``summary.md``, ``findings.md`` and the figures, computed from ``out/runs.csv`` (a section per controller
    when the sweep ran several, then their comparison).
    """
    rows = load_runs(out / 'runs.csv')
    by = group_by(rows, 'controller')
    if len(by) <= 1:
        write_text(out / 'summary.md', summary_markdown(rows, plan))
        write_text(out / 'findings.md', findings_markdown(rows, plan))
        figures(rows, plan, out)
        return
    summaries, findings = [], []
    for k, ((ctl,), sel) in enumerate(by.items()):
        summaries.append(_section(summary_markdown(sel, plan), ctl))
        findings.append(_section(findings_markdown(sel, plan), ctl))
        figures(sel, plan, out, suffix='' if k == 0 else f'_{ctl}')
    write_text(out / 'summary.md', '\n\n'.join(summaries))
    write_text(out / 'findings.md', '\n\n'.join(findings + [controller_comparison(rows)]))


def _section(text: str, controller: str) -> str:
    """A report of one controller's runs as a section: its title names the controller, its headings one level down."""
    lines = text.splitlines()
    head = lines[0].lstrip('# ') + f' -- controller: {controller}'
    return '\n'.join(['# ' + head] + [('#' + x if x.startswith('## ') else x) for x in lines[1:]])


def controller_comparison(rows: list[dict]) -> str:
    """The last section of ``findings.md`` with several controllers: failures per controller, the runs resolved by
    one and not the other (same scenario and seed), and every run the coordination layer still fails with its reason.
    """
    by = group_by(rows, 'controller')
    out = ['# Controllers compared', '']
    sim = {c: simulated(sel) for (c,), sel in by.items()}
    for c, sel in sim.items():
        failed = controller_failures(sel)
        kinds = group_by(failed, 'outcome')
        out.append(f'- {c}: {len(failed)} of {len(sel)} simulated runs failed'
                   + (' (' + ', '.join(f'{k[0]} {len(v)}' for k, v in sorted(kinds.items())) + ')' if kinds else '')
                   + ', unreachable '
                   f'{sum(r["outcome"] == "unreachable" for r in sel)}, violations {sum(r["violations"] or 0 for r in sel)}.')
    names = list(sim)
    if 'mpc' in sim and 'coordinated' in sim:
        alone = {_ident(r): r for r in sim['mpc']}
        layer = {_ident(r): r for r in sim['coordinated']}
        both = sorted(alone.keys() & layer.keys())
        won = [k for k in both if alone[k]['outcome'] != 'reached' and layer[k]['outcome'] == 'reached']
        lost = [k for k in both if alone[k]['outcome'] == 'reached' and layer[k]['outcome'] != 'reached']
        slower = [layer[k]['sim_time_s'] / alone[k]['sim_time_s'] for k in both
                  if alone[k]['outcome'] == layer[k]['outcome'] == 'reached' and alone[k]['sim_time_s']]
        out.append(f'- Same scenario and seed under both ({len(both)} pairs): the layer resolved {len(won)} runs the MPC '
                   f'alone did not, lost {len(lost)} it resolved'
                   + (' (' + '; '.join(_ident_text(k) + f': {layer[k]["outcome"]}' for k in lost) + ')' if lost else '')
                   + (f'; where both arrived, time to goal with the layer / alone: median {fmt(statistics.median(slower), 3)}, '
                      f'max {fmt(max(slower), 3)}' if slower else '') + '.')
        still = controller_failures(layer[k] for k in sorted(layer))
        out.append(f'- Still failing under the layer: {len(still)}' + (':' if still else '.'))
        out += [f'  - {_ident_text(_ident(r))}: {r["outcome"]}; '
                + layer_text(r['coordination_plans'], r['coordination_failed_plans'], r['coordination_stalls'],
                             r.get('coordination_reason'))
                for r in still]
    elif len(names) > 1:
        out.append(f'- Controllers {", ".join(names)}: no pairwise comparison defined.')
    return '\n'.join(out)


def _ident_text(k: tuple) -> str:
    d, r, v, u, n, h, seed = k
    return f'{d} r={r:g} V={v:g} U={u:g} N={n} H={h} seed {seed}'


def _present(rows, key, values):
    have = {r[key] for r in rows}
    return [v for v in values if v in have]


def _by(rows, key, values, func) -> str:
    g = group_by(rows, key)
    return '; '.join(f'{_SHORT[key]}={v}: {func(g[(v,)])}' for v in values if (v,) in g)


_SHORT = {'n_drones': 'N', 'horizon': 'H'}


def summary_markdown(rows: list[dict], plan: SweepPlan) -> str:
    """``summary.md``: plan, outcome counts and the N x H tables."""
    sim = simulated(rows)
    ns, hs = _present(rows, 'n_drones', plan.counts), _present(rows, 'horizon', plan.horizons)
    out = ['# Horizon sweep (Figures 2-3, Section 5.3.1)', '', *plan.describe(), f'- {outcome_sentence(rows)}', '']

    def nh_table(title, func):
        g = group_by(sim, 'n_drones', 'horizon')
        body = [[str(n)] + [func(g[(n, h)]) if (n, h) in g else '' for h in hs] for n in ns]
        return [f'## {title}', '', md_table(['N \\ H'] + [str(h) for h in hs], body), '']

    out += nh_table('Success (reached / simulated runs)', lambda c: '{}/{}'.format(*success(c)))
    out += nh_table('Controller step time [ms], median over runs of the per-run median',
                    lambda c: fmt(median(c, 'step_ms_median'), 1))
    out += nh_table('Run wall time [s], median', lambda c: fmt(median(c, 'wall_time_s'), 2))
    out += nh_table('Jerk integral [m^2/s^5], median', lambda c: fmt(median(c, 'jerk_integral_m2ps5'), 0))
    out += nh_table('MPC steps, median', lambda c: fmt(median(c, 'steps'), 0))
    out += nh_table('Minimum distance [m], smallest over runs',
                    lambda c: fmt(min((r['min_separation_m'] for r in c if r['min_separation_m'] is not None), default=None), 3))
    out += ['## Per configuration: success by N over all horizons and seeds', '']
    body = []
    for (d, r, v, u), cell in group_by(rows, 'domain', 'radius_m', 'v_max_mps', 'u_max_mps2').items():
        g = group_by(cell, 'n_drones')
        body.append([d, fmt(r, 1), fmt(v, 1), fmt(u, 1), fmt(cell[0]['n_dyn_jam_tables'], 2),
                     fmt(cell[0]['n_dyn_jam_definition2'], 3)]
                    + ['{}/{}'.format(*success(g.get((n,), []))) if success(g.get((n,), []))[1]
                       else ('n.p.' if (n,) in g else '') for n in ns])
    out += [md_table(['domain', 'r [m]', 'V [m/s]', 'U [m/s^2]', 'N_dyn_jam (delta3)', 'Def. 2 (theta3)']
                     + [f'N={n}' for n in ns], body), '',
            'n.p. = not placeable by the generator (or only errors); empty = no run (--limit).', '']
    np_rows = [r for r in rows if r['outcome'] == NOT_PLACEABLE]
    if np_rows:
        out += ['## Not placeable', '']
        body = [[d, fmt(r, 1), str(n), str(len(c)), c[0]['error'] or ''] for (d, r, n), c
                in group_by(np_rows, 'domain', 'radius_m', 'n_drones').items()]
        out += [md_table(['domain', 'r [m]', 'N', 'runs', 'generator message (first seed)'], body)]
    return '\n'.join(out)


def _kappa_zero_limit(r=1.0, v=2.5, u=3.0, dt=0.1) -> int:
    h = 1
    while B.kappa(h + 1, dt, r, v, u) == 0:
        h += 1
    return h if B.kappa(1, dt, r, v, u) == 0 else 0


def findings_markdown(rows: list[dict], plan: SweepPlan) -> str:
    """``findings.md``: numbers drawn from the runs, beside the paper's statements."""
    sim = simulated(rows)
    ns, hs = _present(sim, 'n_drones', plan.counts), _present(sim, 'horizon', plan.horizons)
    claims = paper.HORIZON_SWEEP_CLAIMS
    out = ['# Findings: horizon sweep', '', f'- Outcomes: {outcome_sentence(rows)}.',
           f'- Success rate by N (simulated runs, all configurations and horizons): {_by(sim, "n_drones", ns, success_text)}.',
           f'- Success rate by H: {_by(sim, "horizon", hs, success_text)}.']

    def at(pred):
        return [r for r in sim if pred(r['n_drones'])]

    six = claims['success_up_to_n']
    low = at(lambda n: n <= six)
    out.append(f'- Paper: "up to six drones can be coordinated". Ours: N <= {six}: {success_text(low)} reached'
               + (f'; N = {six}: {success_text(at(lambda n: n == six))}.' if six in ns else f' (N = {six} not in this sweep).'))
    seven = six + 1
    out.append('- Paper: "seven drones consistently fail across all horizon values" (and elsewhere "up to seven drones"). '
               + (f'Ours: N = {seven}: {success_text(at(lambda n: n == seven))}.' if seven in ns
                  else f'Ours: N = {seven} not in this sweep.'))
    eight = claims['all_fail_n']
    if eight in ns:
        cells = group_by(at(lambda n: n == eight), 'domain', 'radius_m', 'v_max_mps', 'u_max_mps2', 'horizon')
        any_ok = sum(1 for c in cells.values() if success(c)[0])
        out.append(f'- Paper: "with eight drones, no configuration succeeds". Ours: N = {eight}: '
                   f'{success_text(at(lambda n: n == eight))}; configurations (domain, r, V, U, H) with at least one '
                   f'success at N = {eight}: {any_ok} of {len(cells)}.')
    else:
        out.append(f'- Paper: "with eight drones, no configuration succeeds". Ours: N = {eight} not in this sweep.')
    ok = reached(sim)
    above_t = [r for r in ok if r['n_drones'] > r['n_dyn_jam_tables']]
    above_d = [r for r in ok if r['n_drones'] > r['n_dyn_jam_definition2']]
    out.append(f'- Reached runs with N above the dynamic jamming number of their configuration: {len(above_t)} of '
               f'{len(ok)} above the tables\' delta3/rho_dyn_jam number, {len(above_d)} of {len(ok)} above Definition 2\'s '
               'theta3/rho_dyn number.')
    hmax = _kappa_zero_limit()
    k0 = [r for r in sim if r['kappa'] == 0]
    k0c = [r for r in k0 if (r['conflict_degree_t0'] or 0) > r['kappa']]
    out.append(f'- Horizon budget: in the [0,5]^3 example (r = 1 m, V = 2.5 m/s, U = 3 m/s^2) h_min = 2r/V + V/U = '
               f'{B.headway_min(1.0, 2.5, 3.0):.3f} s, so kappa(H) = floor(H dt / h_min) = 0 for H <= {hmax}. '
               f'In this sweep kappa = 0 in {len(k0)} of {len(sim)} simulated runs (largest kappa: '
               f'{max((r["kappa"] for r in sim), default=0)}); {len(k0c)} of them start with a conflict '
               f'(Delta(G) >= 1 > kappa at t = 0), and {len(reached(k0c))} of those reached their goals although '
               'Theorem 5 declares the MPC problem infeasible whenever Delta(G) > kappa(H).')
    margins = [r['min_separation_margin_m'] for r in sim if r['min_separation_margin_m'] is not None]
    viol = sum(r['violations'] or 0 for r in sim)
    fb_runs = [r for r in sim if (r['fallbacks'] or 0) > 0]
    out.append(f'- Separation: smallest margin ||p_k - p_l|| - (r_k + r_l) over all runs: '
               f'{fmt(min(margins), 4) if margins else "n/a"} m; separation violations: {viol}; runs with controller '
               f'fallbacks: {len(fb_runs)} of {len(sim)} (paper: the minimum distance "stays at or above 2r").')
    def step_ms(c):
        return fmt(median(c, 'step_ms_median'), 1) + ' ms'

    out.append(f'- Controller step time, median by H: {_by(sim, "horizon", hs, step_ms)}; '
               f'by N: {_by(sim, "n_drones", ns, step_ms)}.')
    out.append(f'- Jerk integral, median by H: {_by(sim, "horizon", hs, lambda c: fmt(median(c, "jerk_integral_m2ps5"), 0))} '
               'm^2/s^5.')
    lo, hi = claims['best_horizons']
    short = [r for r in sim if r['horizon'] <= 2]
    mid = [r for r in sim if lo <= r['horizon'] <= hi]
    if short and mid:
        js, jm = median(short, 'jerk_integral_m2ps5'), median(mid, 'jerk_integral_m2ps5')
        out.append(f'- Paper: very short horizons give jerk "exceeding 1500", H = {lo}..{hi} smoother. Ours (jerk integral, '
                   f'median): H <= 2: {fmt(js, 0)}, H = {lo}..{hi}: {fmt(jm, 0)} (ratio {fmt(js / jm if jm else None, 2)}); '
                   'units differ from the paper\'s unlabelled jerk axis.')
    else:
        out.append(f'- Paper: very short horizons give jerk "exceeding 1500", H = {lo}..{hi} smoother. Not testable here: '
                   f'the sweep needs both H <= 2 and H in {lo}..{hi} (has H = {hs}).')
    out.append(f'- MPC steps, median by H: {_by(sim, "horizon", hs, lambda c: fmt(median(c, "steps"), 0))} '
               '(paper: fewer steps with longer horizons).')
    never = []
    for (d, rad, n), cell in group_by([r for r in sim if r['horizon'] >= 2], 'domain', 'radius_m', 'n_drones').items():
        if cell and not success(cell)[0]:
            kinds = group_by(cell, 'outcome')
            never.append(f'{d} r={rad:g} N={n} ({len(cell)} runs: '
                         + ', '.join(f'{k[0]} {len(v)}' for k, v in sorted(kinds.items())) + ')')
    text = '- (domain, r, N) never resolved at any H >= 2: ' + ('; '.join(never) if never else 'none') + '.'
    if any(x.startswith('[0,5]^3 r=1.5 N=2 ') for x in never):
        text += (' That swap is impossible by geometry alone: two r = 1.5 m centres live in a 2 m cube, so their '
                 'difference d lies in [-2,2]^3 with |d| >= 3, a set of 8 disconnected corner regions, and a swap needs '
                 'd -> -d; the controller reports deadlock, correctly.')
    out.append(text)
    np_rows = [r for r in rows if r['outcome'] == NOT_PLACEABLE]
    if np_rows:
        combos = group_by(np_rows, 'domain', 'radius_m', 'n_drones')
        text = ', '.join(f'{d} r={r:g} N={n}' for (d, r, n) in combos)
        out.append(f'- Not placeable by the generator (recorded, not simulated): {len(np_rows)} runs in {len(combos)} '
                   f'(domain, r, N) combinations: {text}.')
    else:
        out.append('- Not placeable by the generator: none.')
    out.append(f'- The paper reports {claims["runs"]} runs for Figure 2; this sweep has {len(sim)} simulated runs.')
    return '\n'.join(out)


def figures(rows: list[dict], plan: SweepPlan, out: Path, suffix: str = '') -> None:
    """Figure 2 heatmaps (all runs, and per domain and radius when there are several) and Figure 3; ``suffix`` ends
    every file name (a second controller's figures).
    """
    from .figures import HEATMAP_PANELS, plot_heatmap_grid, plot_vs_horizon

    ns, hs = list(plan.counts), list(plan.horizons)
    how = {'wall_time_s': 'median', 'jerk_integral_m2ps5': 'median', 'steps': 'median'}

    def grids(sel):
        g = {}
        for key, _, _ in HEATMAP_PANELS:
            if key == 'success_rate':
                f = cell_success
            elif key == 'placeable_runs':
                f = cell_count
            else:
                f = cell_stat(key, how.get(key, 'mean'))
            g[key] = grid(sel, 'n_drones', ns, 'horizon', hs, f)
        return g

    plot_heatmap_grid(grids(rows), hs, ns, out / f'fig2_horizon_sweep{suffix}.png',
                      f'Horizon sweep, all configurations ({len(simulated(rows))} simulated runs)')
    groups = group_by(rows, 'domain', 'radius_m')
    if len(groups) > 1:
        for (d, r), sel in groups.items():
            if simulated(sel):
                plot_heatmap_grid(grids(sel), hs, ns, out / f'fig2_{_slug(d)}_r{r:g}{suffix}.png',
                                  f'Horizon sweep, {d}, r_s = {r:g} m ({len(simulated(sel))} simulated runs)')
    sim = simulated(rows)
    series = {}
    for (n,), sel in sorted(group_by(sim, 'n_drones').items()):
        cells = group_by(sel, 'horizon')
        h_ok = [h for h in hs if (h,) in cells]
        series[n] = {'h': h_ok, 'step_ms': [median(cells[(h,)], 'step_ms_median') for h in h_ok],
                     'jerk': [max(median(cells[(h,)], 'jerk_integral_m2ps5') or 0.0, 1e-6) for h in h_ok],
                     'solved': [2 * success(cells[(h,)])[0] > success(cells[(h,)])[1] for h in h_ok]}
    plot_vs_horizon(series, out / f'fig3_time_jerk_vs_horizon{suffix}.png',
                    'Controller step time and jerk vs horizon (median over configurations and seeds)')

