"""Experiment ``margins``: fixed vs speed-dependent separation margins on the validation configurations (Section 6).

The paper's conclusion proposes a speed-dependent margin "that lets slower drones fly closer
together, while faster drones automatically maintain a greater distance to account for longer
braking distances". Three controllers (:mod:`.controllers`), all the MPC with its braking safety
filter (every run keeps r_i + r_j in continuous time whatever the margin; the margin only decides
which plans the MPC looks for):

* ``mpc``: today's default, the fixed continuous-time margin (``separation_margin_m: auto``, 2-7 cm);
* ``speed-margin``: the same plus c^2 / (4 U) for a pair closing at c (``speed_margin: braking``,
  :mod:`..core.speed_margin`): a slow pair packs as close as ``mpc``'s, a head-on pair at full
  speed keeps V^2 / U more;
* ``fixed-margin``: that braking room at every speed, a fixed margin of the continuous-time margin
  plus V^2 / U (what a designer must set without the speed term; the paper's inflation of the
  radius by the stopping distance V^2 / (2 U) per drone).

On the [0,5]^3 example and the eleven configurations of Figure 7, a validation ladder per
controller (:func:`.validation.run_ladders`: N = 1, 2, ..., resolved when a strict majority of the
placeable seeds reach, stops after 2 unresolved N, at floor(N_dyn_jam) + 2, or when the generator
cannot place N drones with the controller's margin; 3 seeds, 60 s simulated). Reported: the
resolved N per controller, and on the runs two controllers both reached (same configuration, N
and seed) the time to goal and the fallbacks against ``mpc``. Quick (CI): [0,5]^3 up to N = 4 and
[0,9]^3 r2 U3 V5 up to 3, one seed, 20 s.

Report folder: ``runs.csv``, ``summary.md`` (ladders), ``findings.md`` (in numbers from
``runs.csv``), ``margins.png``.
"""

from __future__ import annotations

from pathlib import Path

from .aggregate import unsafe
from .capacity import CUBE5
from .controllers import MARGIN_CONTROLLERS
from .report import fmt, md_table, median, outcome_sentence
from .session import ExperimentOptions
from .validation import (CONFIGS, COLUMNS, LadderPlan, domain_figure, ladder_cap, run_and_report, select_configs,
                         write_ladder_report)

__all__ = ['NAME', 'DESCRIPTION', 'MARGIN_CONFIGS', 'QUICK_CAPS', 'make_plan', 'run', 'write_report', 'paired']

NAME = 'margins'
DESCRIPTION = 'fixed vs speed-dependent separation margins (Section 6): resolved N and time to goal'

MARGIN_CONFIGS = (CUBE5,) + tuple(CONFIGS)
"""The [0,5]^3 example, then the eleven configurations of Figure 7."""

QUICK_CAPS = {CUBE5.label: 4, '[0,9]^3 r2 U3 V5': 3}
"""Quick mode: these configurations, each up to this N."""


def make_plan(options: ExperimentOptions) -> LadderPlan:
    """The ladders of an invocation: configurations (``--only``), controllers (the three unless ``--controllers``),
    seeds (3, quick 1), caps (floor(N_dyn_jam) + 2 or ``--n-max``; quick :data:`QUICK_CAPS`).
    """
    quick = options.quick
    configs = tuple(c for c in MARGIN_CONFIGS if c.label in QUICK_CAPS) if quick else MARGIN_CONFIGS
    configs = select_configs(configs, options.extra.get('only'))
    n_max = options.extra.get('n_max')
    caps = {c.label: QUICK_CAPS[c.label] if quick else ladder_cap(c, False, n_max) for c in configs}
    return LadderPlan(configs, tuple(options.extra.get('controllers', MARGIN_CONTROLLERS)),
                      tuple(range(options.seeds or (1 if quick else 3))), 1 if quick else 2,
                      20.0 if quick else 60.0, n_caps=caps)


def run(options: ExperimentOptions) -> Path:
    """Run (or resume) every ladder and write the report folder; returns it."""
    return run_and_report(options, make_plan(options), write_report, COLUMNS)


def write_report(out: Path, configs) -> None:
    """``summary.md``, ``findings.md`` and ``margins.png`` from ``out/runs.csv``."""
    write_ladder_report(out, configs, summary_markdown, findings_markdown, figure, 'margins.png')


def paired(rows: list[dict], controller: str, reference: str = 'mpc') -> list[tuple[dict, dict]]:
    """(reference run, controller run) of every configuration, N and seed that both reached, in row order."""
    ref = {(r['config'], r['n_drones'], r['seed']): r for r in rows
           if r['controller'] == reference and r['outcome'] == 'reached'}
    return [(ref[k], r) for r in rows if r['controller'] == controller and r['outcome'] == 'reached'
            for k in [(r['config'], r['n_drones'], r['seed'])] if k in ref]


def _delta_text(pairs: list[tuple[dict, dict]], key: str, unit: str, digits: int = 1) -> str:
    """``median +1.2 s (faster in 3, slower in 5, equal in 2)`` of controller - reference over the pairs."""
    if not pairs:
        return 'no run both reached'
    d = [(b[key] or 0) - (a[key] or 0) for a, b in pairs]
    lo, hi = sum(x < -1e-9 for x in d), sum(x > 1e-9 for x in d)
    mid = median([{'d': x} for x in d], 'd')
    return (f'median {mid:+.{digits}f} {unit} over {len(d)} runs (less in {lo}, more in {hi}, '
            f'equal in {len(d) - lo - hi})')


def _arms(rows: list[dict]) -> list[str]:
    return list(dict.fromkeys(r['controller'] for r in rows))


def summary_markdown(rows: list[dict], table: list[dict]) -> str:
    """``summary.md``: the rule, one row per configuration with the resolved N and margin of every controller."""
    seeds = sorted({r['seed'] for r in rows})
    arms = _arms(rows)
    by = {(t['config'], t['controller']): t for t in table}
    out = ['# Margins: fixed vs speed-dependent (Section 6)', '',
           f'- H = 5, dt = 0.1 s, antipodal swaps, seeds {seeds}, simulated time limit '
           f'{rows[0]["time_limit_s"] if rows else "?"} s; MPC fast with the braking safety filter; controllers '
           f'{", ".join(arms)} (mpc: the continuous-time margin only; speed-margin: + c^2 / (4 U) for a pair '
           'closing at c; fixed-margin: + V^2 / U always).',
           '- resolved(N): reached in a strict majority of the placeable seeds; ladder N = 1, 2, ... stops after '
           f'{rows[0]["patience"] if rows else "?"} consecutive unresolved N, when the generator cannot place N drones '
           'with the controller\'s margin, or at the cap.',
           f'- {outcome_sentence(rows)}', '']
    body = []
    for cfg in dict.fromkeys(t['config'] for t in table):
        cells = []
        for a in arms:
            t = by.get((cfg, a))
            cells.append('—' if t is None else f'{t["resolved"]}{" (cap)" if t["capped"] else ""}')
        body.append([cfg] + cells)
    out += [md_table(['configuration'] + [f'resolved N, {a}' for a in arms], body), '']
    body = []
    for a in arms:
        sel = [r for r in rows if r['controller'] == a]
        ok = [r for r in sel if r['outcome'] == 'reached']
        body.append([a, str(len(sel)), str(len(ok)), fmt(median(ok, 'time_to_goal_s'), 1),
                     str(sum(int(r.get('fallbacks') or 0) for r in sel)),
                     str(sum(int(r.get('violations') or 0) + int(r.get('airspace_violations') or 0) for r in sel)),
                     fmt(min((r['min_separation_margin_ct_m'] for r in sel
                              if r.get('min_separation_margin_ct_m') is not None), default=None), 4)])
    out += [md_table(['controller', 'runs', 'reached', 'time to goal, median [s]', 'fallbacks', 'violations',
                      'least margin in continuous time [m]'], body)]
    return '\n'.join(out)


def findings_markdown(rows: list[dict], table: list[dict]) -> str:
    """``findings.md``: resolved N and time to goal per controller against ``mpc``, in numbers from the runs."""
    arms = _arms(rows)
    by = {(t['config'], t['controller']): t for t in table}
    configs = list(dict.fromkeys(t['config'] for t in table))
    out = ['# Findings: margins', '', f'- Outcomes: {outcome_sentence(rows)}.',
           '- Resolved N per configuration (' + ' / '.join(arms) + '): ' + '; '.join(
               f'{c}: ' + ' / '.join(f'{by[(c, a)]["resolved"]}{"+" if by[(c, a)]["capped"] else ""}'
                                     if (c, a) in by else '—' for a in arms) for c in configs)
           + ' ("+": the ladder hit its cap).']
    out.append(f'- Separation or airspace violations in continuous time: {sum(map(unsafe, rows))} of {len(rows)} runs.')
    for a in arms:
        if a == 'mpc' or 'mpc' not in arms:
            continue
        both = [c for c in configs if (c, 'mpc') in by and (c, a) in by]
        more = [c for c in both if by[(c, a)]['resolved'] > by[(c, 'mpc')]['resolved']]
        fewer = [c for c in both if by[(c, a)]['resolved'] < by[(c, 'mpc')]['resolved']]
        pairs = paired(rows, a)
        out.append(f'- {a} against mpc: resolved more drones in {len(more)} of {len(both)} configurations'
                   + (' (' + ', '.join(f'{c}: {by[(c, "mpc")]["resolved"]} -> {by[(c, a)]["resolved"]}' for c in more)
                      + ')' if more else '')
                   + f', fewer in {len(fewer)}'
                   + (' (' + ', '.join(f'{c}: {by[(c, "mpc")]["resolved"]} -> {by[(c, a)]["resolved"]}' for c in fewer)
                      + ')' if fewer else '')
                   + f'; time to goal where both reached: {_delta_text(pairs, "time_to_goal_s", "s")}; '
                   f'fallbacks: {_delta_text(pairs, "fallbacks", "per run", 0)}.')
    if 'speed-margin' in arms and 'fixed-margin' in arms:
        both = [c for c in configs if (c, 'speed-margin') in by and (c, 'fixed-margin') in by]
        more = [c for c in both if by[(c, 'speed-margin')]['resolved'] > by[(c, 'fixed-margin')]['resolved']]
        out.append(f'- The same braking room, speed-dependent instead of fixed: speed-margin resolved more drones than '
                   f'fixed-margin in {len(more)} of {len(both)} configurations; summed resolved N '
                   f'{sum(by[(c, "speed-margin")]["resolved"] for c in both)} vs '
                   f'{sum(by[(c, "fixed-margin")]["resolved"] for c in both)}.')
    capped = [f'{t["config"]} ({t["controller"]})' for t in table if t['capped']]
    if capped:
        out.append(f'- Ladders that hit their cap (the true count may be higher): {len(capped)} of {len(table)}.')
    return '\n'.join(out)


def figure(table: list[dict], path: Path) -> None:
    """Per domain: the analytic numbers and the resolved N of every controller."""
    domain_figure(table, path, (('cube5', '[0,5]^3, r = 1 m'), ('cube8', '[0,8]^3, r_s = 1 m'),
                                ('cube9', '[0,9]^3, r_s in {1, 1.5, 2} m')), {},
                  title='Margins: drones resolved, fixed vs speed-dependent (hatched: cap reached)')
