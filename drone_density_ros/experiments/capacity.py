"""Experiment ``capacity``: the largest N every seed resolves, with the MPC alone and with the coordination layer.

The question of the paper, asked of the controller without the validation ladder's cap: how many
drones can swap in a given airspace? For every configuration of Figure 7 (the five [0,8]^3 and
six [0,9]^3 ones, :data:`.validation.CONFIGS`) and the [0,5]^3 example of Sections 5.1-5.3.1
(r = 1 m, V = 2.5 m/s, U = 3 m/s^2, Qp = 6, R = 1), a ladder per controller
(:mod:`.controllers`: ``mpc``, the MPC alone; ``coordinated``, the MPC under the coordination
layer) raises N = 2, 3, ... (H = 5, antipodal swaps, seeds 0..S-1):

* **resolved(N)**: every placeable seed ``reached`` (all drones at their goals within the
  simulated time limit; rule ``all`` of :func:`.validation.level_verdict`);
* the ladder stops after ``patience`` consecutive unresolved N (full 2, quick 1), when no seed
  can be placed, or at the cap: the configuration's finite packing number (:mod:`..core.packing`,
  the most balls our search fits in the domain; ``--n-max K`` lowers it);
* **capacity** = the largest resolved N (and, beside it, the largest N up to which every N resolved: a
  crowd can fail at N and arrive at N + 1, so the two can differ); what stopped the next N is reported from its runs
  (outcomes, and for the layer its last reason: no plan within the search budget, or a stalled
  flight).

Full mode: 3 seeds, 90 s simulated time limit (crowds near capacity take longer than the 60 s of
the validation ladder to arrive). Quick (CI): the [0,5]^3 example and [0,9]^3 r2 U3 V5, N up
to 4 and 3, one seed, 20 s.

Report folder: ``runs.csv``, ``summary.md`` (ladders beside the paper's numbers), ``findings.md``
(in numbers from ``runs.csv``), ``capacity.png``.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

from . import paper
from .controllers import LAYER_CONTROLLERS, layer_text
from .report import fmt, load_runs, md_table, outcome_sentence, write_text
from .session import ExperimentOptions
from .validation import (CONFIGS, COLUMNS, Config, LadderPlan, finite_packing, controller_comparison, domain_figure,
                         ladder_table, run_and_report, select_configs)

__all__ = ['NAME', 'DESCRIPTION', 'CUBE5', 'CAPACITY_CONFIGS', 'QUICK_CAPS', 'make_plan', 'run', 'write_report']

NAME = 'capacity'
DESCRIPTION = 'the largest N every seed resolves, MPC alone vs the coordination layer, up to the packing number'

CUBE5 = Config('cube5', 1.0, 3.0, 2.5, 6.0, 1.0)
"""The worked example of Sections 5.1-5.2 and the horizon sweep's cube: [0,5]^3, r = 1 m, U = 3, V = 2.5, Qp = 6, R = 1."""

CAPACITY_CONFIGS = (CUBE5,) + tuple(CONFIGS)
"""The [0,5]^3 example, then the eleven configurations of Figure 7."""

QUICK_CAPS = {CUBE5.label: 4, '[0,9]^3 r2 U3 V5': 3}
"""Quick mode: these configurations, each up to this N."""

TIME_LIMIT_S = {True: 20.0, False: 90.0}
"""Simulated time limit [s] (quick, full)."""


def make_plan(options: ExperimentOptions) -> LadderPlan:
    """The ladders of an invocation: configurations (``--only``), controllers (both unless ``--controllers``),
    seeds, caps (the finite packing number, or ``--n-max`` when lower).
    """
    quick = options.quick
    configs = tuple(c for c in CAPACITY_CONFIGS if c.label in QUICK_CAPS) if quick else CAPACITY_CONFIGS
    configs = select_configs(configs, options.extra.get('only'))
    n_max = options.extra.get('n_max')
    caps = {}
    for c in configs:
        packing = finite_packing(c.side, c.radius)
        cap = QUICK_CAPS[c.label] if quick else packing
        caps[c.label] = min(cap, packing if n_max in (None, 'packing') else int(n_max))
    return LadderPlan(configs, tuple(options.extra.get('controllers', LAYER_CONTROLLERS)),
                      tuple(range(options.seeds or (1 if quick else 3))), 1 if quick else 2, TIME_LIMIT_S[quick],
                      rule='all', n_start=2, n_caps=caps)


def run(options: ExperimentOptions) -> Path:
    """Run (or resume) every ladder and write the report folder; returns it."""
    return run_and_report(options, make_plan(options), write_report, COLUMNS)


def write_report(out: Path, configs) -> None:
    """``summary.md``, ``findings.md`` and ``capacity.png`` from ``out/runs.csv``."""
    rows = load_runs(out / 'runs.csv')
    table = ladder_table(rows, configs)
    for t in table:
        t['next'] = next_level(rows, t)
    write_text(out / 'summary.md', summary_markdown(rows, table))
    write_text(out / 'findings.md', findings_markdown(rows, table))
    figure(table, out / 'capacity.png')


def next_level(rows: list[dict], t: dict) -> dict | None:
    """What stopped the ladder ``t`` above its capacity: the runs at N = capacity + 1 (outcome counts, and the
    layer's last reasons), or None when that level was not run (the cap, or the generator's limit).
    """
    n = t['resolved'] + 1 if t['resolved'] else min(t['levels'])
    sel = [r for r in rows if r['config'] == t['config'] and r['controller'] == t['controller'] and r['n_drones'] == n]
    if not sel:
        return None
    reasons = Counter(str(r.get('coordination_reason')) for r in sel
                      if r['outcome'] != 'reached' and r.get('coordination_reason') not in (None, ''))
    return {'n': n, 'outcomes': Counter(r['outcome'] for r in sel), 'reasons': reasons,
            'plans': sum(int(r.get('coordination_plans') or 0) for r in sel),
            'failed_plans': sum(int(r.get('coordination_failed_plans') or 0) for r in sel),
            'stalls': sum(int(r.get('coordination_stalls') or 0) for r in sel)}


def next_text(t: dict) -> str:
    """What stopped ladder ``t`` above its capacity (``t['next']``, :func:`next_level`):
    ``N = 9: deadlock 2, reached 1 (layer: 3 plans found, 2 searches failed, 1 flights stalled; last reason ...)``.
    """
    nx = t['next']
    if nx is None:
        return 'not run yet' if t['climbing'] else 'not run (cap or generator limit)'
    text = f'N = {nx["n"]}: ' + ', '.join(f'{o} {k}' for o, k in sorted(nx['outcomes'].items()))
    if nx['plans'] or nx['failed_plans'] or nx['stalls']:
        reason = nx['reasons'].most_common(1)[0][0] if nx['reasons'] else ''
        text += f' ({layer_text(nx["plans"], nx["failed_plans"], nx["stalls"], reason)})'
    return text


def _contiguous(t: dict) -> int | None:
    """The largest N up to which every N of ladder ``t`` resolved, or None when its first N did not."""
    return t['contiguous'] if t['contiguous'] >= min(t['levels']) else None


def _paper_packing(t: dict) -> str:
    return paper.PACKING_LIMITS.get((t['domain_label'], t['radius']), '—')


def summary_markdown(rows: list[dict], table: list[dict]) -> str:
    """``summary.md``: the rule, outcome counts, one row per configuration and controller."""
    seeds = sorted({r['seed'] for r in rows})
    out = ['# Capacity: the largest N every seed resolves', '',
           f'- H = 5, dt = 0.1 s, antipodal swaps, seeds {seeds}, simulated time limit '
           f'{rows[0]["time_limit_s"] if rows else "?"} s; MPC fast, no terminal condition; controllers '
           f'{", ".join(dict.fromkeys(r["controller"] for r in rows))}.',
           '- resolved(N): reached (all drones at their goals within the simulated time limit) in every placeable seed. '
           f'Ladder N = 2, 3, ... stops after {rows[0]["patience"] if rows else "?"} consecutive unresolved N, when the '
           'generator cannot place N drones, or at the cap (the finite packing number unless --n-max).',
           f'- {outcome_sentence(rows)}', '']
    body = []
    for t in table:
        body.append([t['config'], t['controller'], str(t['packing_finite']), _paper_packing(t),
                     fmt(t['n_dyn_jam_tables'], 2), fmt(t['n_dyn_jam_definition2'], 3),
                     '—' if t['paper_resolved'] is None else str(t['paper_resolved']),
                     str(t['resolved']) + (' (cap)' if t['capped'] else ''), str(_contiguous(t) or 'none'), next_text(t),
                     t['stop']])
    out += [md_table(['configuration', 'controller', 'finite packing (ours)', 'packing bound (paper)',
                      'N_dyn_jam (delta3)', 'Def. 2 (theta3)', 'paper resolved', 'capacity', 'every N up to it resolved',
                      'what stopped the next N', 'ladder stopped'], body), '']
    return '\n'.join(out)


def findings_markdown(rows: list[dict], table: list[dict]) -> str:
    """``findings.md``: capacities beside the paper's numbers, the layer against the MPC alone, from the runs."""
    out = ['# Findings: capacity', '', f'- Outcomes: {outcome_sentence(rows)}.',
           '- Definition: capacity = the largest N whose runs reached their goals in every placeable seed (simulated '
           'time limit, never a wall-clock timeout).',
           '- Capacity per configuration: ' + '; '.join(
               f'{t["config"]} ({t["controller"]}): {t["resolved"]}{"+" if t["capped"] else ""}'
               + (' so far' if t['climbing'] else '') for t in table)
           + ' ("+": the ladder reached its cap; "so far": the ladder was still climbing).']
    gaps = [t for t in table if t['contiguous'] < t['resolved']]
    out.append('- Ladders with an unresolved N below their capacity (capacity is the largest resolved N; the '
               '"every N up to it" column of summary.md is the largest N below which every N resolved): '
               + ('; '.join(f'{t["config"]} ({t["controller"]}): capacity {t["resolved"]}, '
                            + (f'every N up to {_contiguous(t)}' if _contiguous(t) is not None
                               else f'not even N = {min(t["levels"])}') + ' (unresolved: '
                            + ', '.join(str(n) for n, lv in t['levels'].items() if n < t['resolved'] and lv[2] == 'unresolved')
                            + ')' for t in gaps) if gaps else 'none') + '.')
    climbing = [t for t in table if t['climbing']]
    if climbing:
        out.append(f'- Incomplete: {len(climbing)} of {len(table)} ladders were still climbing when the runs stopped '
                   '(--limit, an interrupt, --cached-only); they are left out of every comparison below.')
    table = [t for t in table if not t['climbing']]
    if len({t['controller'] for t in table}) > 1:
        out.append(controller_comparison(table))
    stopped = [f'{t["config"]} ({t["controller"]}): {next_text(t)}' for t in table if not t['capped']]
    out.append('- What stopped the next N: ' + ('; '.join(stopped) if stopped else 'nothing: every ladder reached its cap')
               + '.')
    above = [t for t in table if t['resolved'] > math.floor(t['n_dyn_jam_tables'])]
    out.append(f'- Against the paper\'s claim that the controller never exceeds N_dyn_jam (delta3 |Omega| / '
               f'V(B_rho_dyn_jam), Tables 1-2): capacity above floor(N_dyn_jam) in {len(above)} of {len(table)} '
               'ladders' + (': ' + ', '.join(f'{t["config"]} ({t["controller"]}) {t["resolved"]} > '
                                             f'{fmt(t["n_dyn_jam_tables"], 2)}' for t in above) if above else '') + '.')
    above2 = [t for t in table if t['resolved'] > t['n_dyn_jam_definition2']]
    out.append(f'- Above Definition 2\'s number (theta3 |Omega| / V(B_rho_dyn)): {len(above2)} of {len(table)} ladders.')
    with_paper = [t for t in table if t['paper_resolved'] is not None]
    hi = [t for t in with_paper if t['resolved'] > t['paper_resolved']]
    lo = [t for t in with_paper if t['resolved'] < t['paper_resolved']]
    out.append(f'- Against the paper\'s resolved counts (Figure 7, majority of seeds, H = 5): ours higher in {len(hi)}, '
               f'equal in {len(with_paper) - len(hi) - len(lo)}, lower in {len(lo)} of {len(with_paper)} ladders'
               + (' (lower: ' + ', '.join(f'{t["config"]} ({t["controller"]}) {t["resolved"]} < {t["paper_resolved"]}'
                                          for t in lo) + ')' if lo else '') + '.')
    fill = [f'{t["config"]} ({t["controller"]}) {t["resolved"]}/{t["packing_finite"]}' for t in table]
    out.append('- Capacity as a share of the finite packing number (the most drones that fit at rest): '
               + ', '.join(fill) + '.')
    over = [t for t in table if str(_paper_packing(t)).isdigit() and t['packing_finite'] > int(_paper_packing(t))]
    if over:
        out.append('- Finite packing above the paper\'s static packing bound (a contradiction of Theorem 1): '
                   + ', '.join(f'{t["config"]} {t["packing_finite"]} > {_paper_packing(t)}' for t in over) + '.')
    capped = [t for t in table if t['capped']]
    if capped:
        out.append('- Ladders that reached their cap (the capacity may be higher): '
                   + ', '.join(f'{t["config"]} ({t["controller"]}, N_max = {t["n_cap"]})' for t in capped) + '.')
    return '\n'.join(out)


def figure(table: list[dict], path: Path) -> None:
    """Per domain: the analytic numbers, our finite packing, the paper's resolved counts and our capacities."""
    domain_figure(table, path, (('cube5', '[0,5]^3, r = 1 m (Section 5.1 example)'), ('cube8', '[0,8]^3, r_s = 1 m'),
                                ('cube9', '[0,9]^3, r_s in {1, 1.5, 2} m')),
                  {'finite packing': 'packing_finite', 'paper resolved': 'paper_resolved'},
                  title='Capacity: drones every seed resolves (hatched: the ladder reached its cap)')
