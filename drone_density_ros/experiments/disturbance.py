"""Experiment ``disturbance``: the closed loop under wind and imperfect odometry, robust and not (Section 6 of the paper).

For two families -- the [0,5]^3 example (r = 1 m, antipodal swaps, the paper's jam) and [0,8]^3 with r = 1 m
(random starts and goals, sparse to dense) -- at disturbance bounds W in :data:`LEVELS` and two odometry levels
(:data:`NOISE`: exact, or 2 cm / 5 cm/s with 50 ms odometry and 50 ms command latency), every configuration
is flown three ways, all with the same drones (placed where the robust controller's grown radii fit, then
listed explicitly in every run of the configuration):

* ``robust``: the robust controller (:mod:`..core.uncertainty.robust`: a nominal swarm planned with radii
  grown by the tube, deviation feedback): separation guaranteed for every realisation within the bounds;
* ``trusting``: the scenario's MPC on the estimates as if they were exact (what happens without the guarantee);
* ``exact``: the MPC without any uncertainty (no wind, exact odometry): the undisturbed reference.

Per run (``runs.csv``): outcome, arrival time (the nominal swarm's for the robust controller, the true drones
within the tube of it), the least separation and airspace margins of the true drones in continuous time,
violations, fallbacks, the tube (z_p, c_max), the largest deviation and disturbance that occurred. The
delay of a run is its arrival time minus the configuration's ``exact`` run (the price of robustness plus the
wind's own delay). ``wave`` runs: one drone pushed back at W = 0.5 m/s^2 for 1 s, against the same run
without the push (:mod:`..core.uncertainty.wave`): when the perturbation reaches each drone (onset, > 1 cm)
against its hop distance in the swap's conflict graph, and each drone's arrival delay.

Full: seeds 0, 1; [0,5]^3 N in {2, 3, 4}, [0,8]^3 N in {4, 8, 16, 24}; W in {0, 0.25, 0.5, 1}; wave runs on
[0,8]^3 N in {8, 16, 24}. Quick (CI): [0,5]^3 N = 2 at W in {0, 0.5}, both odometry levels, one seed, and one
wave run (N = 4 in [0,8]^3) per controller. A level the controller cannot certify (no gains, or the grown
radii do not fit the starts and goals) is ``not_placeable`` with the loader's reason in ``error``.

Report folder: ``runs.csv``, ``summary.md``, ``findings.md`` (in numbers from ``runs.csv``), ``disturbance.png``.
"""

from __future__ import annotations

import json
import statistics
from collections import Counter
from pathlib import Path

from .aggregate import least_margin, unsafe
from .report import fmt, load_runs, md_table, outcome_sentence, write_text
from .session import ExperimentOptions, run_fixed_plan
from .spec import RunSpec, spread_subset, with_drones_listed
from .worker import NOT_PLACEABLE, RESULT_FIELDS

__all__ = ['NAME', 'DESCRIPTION', 'LEVELS', 'NOISE', 'FAMILIES', 'COLUMNS', 'make_specs', 'run', 'write_report']

NAME = 'disturbance'
DESCRIPTION = 'wind and imperfect odometry: success, delay, margins, the spread of a perturbation; robust vs trusting'

LEVELS = (0.0, 0.25, 0.5, 1.0)
"""Disturbance bounds W [m/s^2] of the full mode."""

NOISE = {'exact': {}, 'odometry': {'position_noise_m': 0.02, 'velocity_noise_mps': 0.05, 'odom_latency_max_s': 0.05,
                                   'command_latency_max_s': 0.05}}
"""Odometry levels: label -> the ``uncertainty:`` fields."""

FAMILIES = {
    'cube5': {'domain': {'type': 'cube', 'side': 5.0}, 'generator': 'antipodal', 'counts': (2, 3, 4), 'wave': ()},
    'cube8': {'domain': {'type': 'cube', 'side': 8.0}, 'generator': 'random', 'counts': (4, 8, 16, 24),
              'wave': (8, 16, 24)},
}
"""The families: domain, generator, drone counts, and the counts of the wave runs."""

CONTROLLERS = ('robust', 'trusting', 'exact')
WAVE_W = 0.5
TIME_LIMIT_S = 60.0

PARAM_COLUMNS = ('key', 'kind', 'family', 'generator', 'controller', 'n_drones', 'w_max_mps2', 'noise', 'seed',
                 'time_limit_s')
COLUMNS = PARAM_COLUMNS + tuple(c for c in RESULT_FIELDS if c not in PARAM_COLUMNS)
"""Columns of ``runs.csv``."""


def _scenarios(family: str, n: int, w: float, noise: str, seed: int, pulse: bool = False) -> dict:
    """Controller -> the YAML-form scenario of one configuration, the same drones in each (module docstring):
    generated for the robust controller's tube, then listed; left to the generator when they cannot be placed
    (the runs are then ``not_placeable`` with the loader's reason).
    """
    f = FAMILIES[family]
    unc = {'accel_disturbance_max': float(w), **NOISE[noise], 'seed': int(seed), 'robust': True}
    if pulse:
        unc.update(disturbance='pulse', pulse_drone=0, pulse_start_s=1.0, pulse_duration_s=1.0)
    base = {'name': f'{family}_n{n}_w{w:g}_{noise}', 'domain': dict(f['domain']), 'v_max': 2.5, 'u_max': 3.0, 'dt': 0.1,
            'drones': {'count': int(n), 'radius': 1.0, 'generator': f['generator'], 'seed': int(seed)},
            'mpc': {'horizon': 5, 'seed': int(seed)}, 'run': {'time_limit_s': TIME_LIMIT_S}, 'uncertainty': unc}
    base = with_drones_listed(base)
    exact = {k: v for k, v in base.items() if k != 'uncertainty'}
    return {'robust': base, 'trusting': {**base, 'uncertainty': {**unc, 'robust': False}}, 'exact': exact}


def make_specs(quick: bool, seeds: int | None = None) -> list[RunSpec]:
    """Every run of the quick (CI) or full plan (module docstring), in report order."""
    seed_list = tuple(range(seeds or (1 if quick else 2)))
    families = {'cube5': {**FAMILIES['cube5'], 'counts': (2,)}, 'cube8': {**FAMILIES['cube8'], 'counts': (), 'wave': (4,)}} \
        if quick else FAMILIES
    levels = (0.0, 0.5) if quick else LEVELS
    specs = []
    def params(kind, family, controller, n, w, noise, seed):
        return {'kind': kind, 'family': family, 'generator': FAMILIES[family]['generator'], 'controller': controller,
                'n_drones': n, 'w_max_mps2': w, 'noise': noise, 'seed': seed, 'time_limit_s': TIME_LIMIT_S}

    for family, f in families.items():
        for n in f['counts']:
            for w in levels:
                for noise in NOISE:
                    for seed in seed_list:
                        runs = _scenarios(family, n, w, noise, seed)
                        for controller in CONTROLLERS if (w, noise) != (0.0, 'exact') else ('exact',):
                            specs.append(RunSpec('simulate', runs[controller], seed,
                                                 params('simulate', family, controller, n, w, noise, seed)))
        for n in f['wave']:
            for seed in seed_list:
                runs = _scenarios(family, n, WAVE_W, 'odometry', seed, pulse=True)
                for controller in ('robust', 'trusting'):
                    specs.append(RunSpec('wave', runs[controller], seed,
                                         params('wave', family, controller, n, WAVE_W, 'odometry', seed)))
    return specs


def run(options: ExperimentOptions) -> Path:
    """Run (or resume) the plan and write the report folder; returns it."""
    specs = make_specs(options.quick, options.seeds)
    out = run_fixed_plan(options, specs, spread_subset(specs, options.limit), COLUMNS)
    write_report(out)
    return out


# ---------------------------------------------------------------------------------------------
# The report (pure functions of runs.csv)


def _arrival(r: dict):
    return r.get('time_to_goal_s') if r.get('outcome') == 'reached' else None


def _cell_key(r: dict) -> tuple:
    return (r['family'], r['n_drones'], r['w_max_mps2'], r['noise'], r['seed'])


def _reference(rows: list[dict]) -> dict:
    """Configuration (family, n, W, odometry, seed) -> arrival time [s] of its ``exact`` run (the same drones)."""
    return {_cell_key(r): _arrival(r) for r in rows if r['kind'] == 'simulate' and r['controller'] == 'exact'}


def _delays(rows: list[dict], ref: dict) -> list[float]:
    out = []
    for r in rows:
        a, b = _arrival(r), ref.get(_cell_key(r))
        if a is not None and b is not None:
            out.append(a - b)
    return out


def _cells(rows: list[dict]):
    sims = [r for r in rows if r['kind'] == 'simulate']
    keys = sorted({(r['family'], r['n_drones'], r['w_max_mps2'], r['noise']) for r in sims},
                  key=lambda k: (k[0], k[1], k[2], list(NOISE).index(k[3]) if k[3] in NOISE else 9))
    for key in keys:
        sel = [r for r in sims if (r['family'], r['n_drones'], r['w_max_mps2'], r['noise']) == key]
        yield key, {c: [r for r in sel if r['controller'] == c] for c in CONTROLLERS}


def _summary_of(cell: list[dict], ref: dict) -> dict:
    placed = [r for r in cell if r['outcome'] != NOT_PLACEABLE]
    reached = [r for r in placed if r['outcome'] == 'reached']
    delays = _delays(placed, ref)
    margins = [m for m in (least_margin(r) for r in placed) if m is not None]
    return {'runs': len(cell), 'placed': len(placed), 'reached': len(reached),
            'unsafe': sum(unsafe(r) for r in placed),
            'violations': sum((r.get('violations') or 0) + (r.get('airspace_violations') or 0) for r in placed),
            'delay': statistics.median(delays) if delays else None, 'margin': min(margins) if margins else None,
            'fallbacks': sum(r.get('fallbacks') or 0 for r in placed),
            'z_p': next((r.get('uncertainty_z_p') for r in placed if r.get('uncertainty_z_p') is not None), None),
            'outcomes': Counter(r['outcome'] for r in cell)}


def _outcomes(c: Counter) -> str:
    return ', '.join(f'{k} {v}' for k, v in sorted(c.items())) or '—'


def summary_markdown(rows: list[dict]) -> str:
    """``summary.md``: one row per configuration (family, N, W, odometry), both controllers."""
    ref = _reference(rows)
    body = []
    for (family, n, w, noise), by in _cells(rows):
        rb, tr, ex = (_summary_of(by[c], ref) for c in CONTROLLERS)
        if not rb['runs']:                        # W = 0 with exact odometry: only the exact run
            rb = ex
        body.append([family, str(n), fmt(w), noise, fmt(rb['z_p'], 3), _outcomes(ex['outcomes']), _outcomes(rb['outcomes']),
                     fmt(rb['delay'], 1), fmt(rb['margin'], 3), str(rb['unsafe']),
                     _outcomes(tr['outcomes']) if tr['runs'] else '—', fmt(tr['margin'], 3) if tr['runs'] else '—',
                     str(tr['unsafe']) if tr['runs'] else '—'])
    out = ['# Disturbance: wind and imperfect odometry, robust vs trusting', '',
           '- dt = 0.1 s, H = 5, r = 1 m, V = 2.5 m/s, U = 3 m/s^2; odometry "odometry": 2 cm, 5 cm/s, 50 ms odometry + '
           '50 ms command latency; gusts piecewise constant over 1 s, magnitude uniform in [0, W].',
           '- delay: arrival minus the exact run of the same drones (no wind, exact odometry), median over seeds; '
           'margin: least continuous-time separation or airspace margin of the true drones [m]; unsafe: runs with any '
           'violation.', f'- {outcome_sentence(rows)}', '',
           md_table(['family', 'N', 'W [m/s^2]', 'odometry', 'tube z_p [m]', 'exact: outcomes', 'robust: outcomes', 'delay [s]',
                     'margin [m]', 'unsafe', 'trusting: outcomes', 'margin [m]', 'unsafe'], body), '']
    waves = wave_table(rows)
    if waves:
        out += ['## One drone pushed back (W = 0.5 m/s^2 for 1 s at t = 1 s)', '',
                md_table(['controller', 'hops', 'drones', 'reached by the wave', 'median onset [s]', 'median delay [s]'],
                         [[w['controller'], str(w['hops']), str(w['drones']), str(w['reached']), fmt(w['onset'], 2),
                           fmt(w['delay'], 2)] for w in waves]), '']
    return '\n'.join(out)


def wave_table(rows: list[dict]) -> list[dict]:
    """Per controller and hop distance: drones, how many the perturbation reached, median onset and delay [s]."""
    acc: dict = {}
    for r in rows:
        if r['kind'] != 'wave' or r['outcome'] in (NOT_PLACEABLE, 'error') or not r.get('wave_hops'):
            continue
        hops, onset, delay = (json.loads(r[k]) for k in ('wave_hops', 'wave_onset_s', 'wave_delay_s'))
        for j, h in enumerate(hops):
            if h is None or h == 0:
                continue
            a = acc.setdefault((r['controller'], h), {'drones': 0, 'onsets': [], 'delays': []})
            a['drones'] += 1
            if onset[j] is not None:
                a['onsets'].append(onset[j])
            if delay[j] is not None:
                a['delays'].append(delay[j])
    return [{'controller': c, 'hops': h, 'drones': a['drones'], 'reached': len(a['onsets']),
             'onset': statistics.median(a['onsets']) if a['onsets'] else None,
             'delay': statistics.median(a['delays']) if a['delays'] else None} for (c, h), a in sorted(acc.items())]


def findings_markdown(rows: list[dict]) -> str:
    """``findings.md``: the guarantee, the need, the price and the wave, in numbers from the runs."""
    ref = _reference(rows)
    sims = [r for r in rows if r['kind'] == 'simulate' and r['outcome'] != NOT_PLACEABLE]
    out = ['# Findings: disturbance', '', f'- Outcomes: {outcome_sentence(rows)}.']
    for c in CONTROLLERS:
        sel = [r for r in sims if r['controller'] == c]
        if not sel:
            continue
        bad = [r for r in sel if unsafe(r)]
        margins = [m for m in (least_margin(r) for r in sel) if m is not None]
        out.append(f'- {c}: {len(bad)} of {len(sel)} runs with a separation or airspace violation in continuous time'
                   + (f' (least margin {fmt(min(margins), 4)} m)' if margins else '') + '; reached '
                   f'{sum(r["outcome"] == "reached" for r in sel)} of {len(sel)}.')
    for w in sorted({r['w_max_mps2'] for r in sims}):
        sel = [r for r in sims if r['controller'] == 'robust' and r['w_max_mps2'] == w]
        delays = _delays(sel, ref)
        zs = sorted({round(r['uncertainty_z_p'], 4) for r in sel if r.get('uncertainty_z_p') is not None})
        out.append(f'- Robust at W = {fmt(w)} m/s^2: reached {sum(r["outcome"] == "reached" for r in sel)} of {len(sel)}; '
                   f'median delay {fmt(statistics.median(delays) if delays else None, 1)} s over {len(delays)} arrivals; '
                   f'tube z_p {", ".join(fmt(z, 3) for z in zs) or "—"} m.')
    refused = [r for r in rows if r['outcome'] == NOT_PLACEABLE]
    if refused:
        by = Counter((r['family'], r['w_max_mps2'], r['noise']) for r in refused)
        out.append('- Not certifiable (the tube leaves no room for the drones, or no gains): '
                   + '; '.join(f'{f} W = {fmt(w)} {n}: {k} runs' for (f, w, n), k in sorted(by.items())) + '.')
    exceeded = sum(r.get('uncertainty_tube_exceeded') or 0 for r in sims if r['controller'] == 'robust')
    out.append(f'- Estimates outside the bounds (robust runs, ticks): {exceeded}.')
    for w in wave_table(rows):
        out.append(f'- Wave ({w["controller"]}): {w["reached"]} of {w["drones"]} drones at {w["hops"]} hop(s) were moved '
                   f'more than 1 cm by the push, median onset {fmt(w["onset"], 2)} s, median arrival delay '
                   f'{fmt(w["delay"], 2)} s.')
    return '\n'.join(out)


def figure(rows: list[dict], path: Path) -> None:
    """Success and unsafe runs against W, the robust controller's delay against W, the wave's onset against hops."""
    from .figures import _pyplot, _save

    plt = _pyplot()
    ref = _reference(rows)
    sims = [r for r in rows if r['kind'] == 'simulate' and r['outcome'] != NOT_PLACEABLE]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for c, style in zip(('robust', 'trusting'), ('-o', '--s')):
        for noise in NOISE:
            ws = sorted({r['w_max_mps2'] for r in sims if r['controller'] == c and r['noise'] == noise})
            sel = [[r for r in sims if r['controller'] == c and r['noise'] == noise and r['w_max_mps2'] == w] for w in ws]
            if ws:
                axes[0].plot(ws, [sum(r['outcome'] == 'reached' for r in s) / len(s) for s in sel], style,
                             label=f'{c}, {noise}: reached')
                axes[0].plot(ws, [sum(unsafe(r) for r in s) / len(s) for s in sel], style, alpha=0.4,
                             label=f'{c}, {noise}: unsafe')
                if c == 'robust':
                    axes[1].plot(ws, [statistics.median(d) if (d := _delays(s, ref)) else float('nan') for s in sel],
                                 style, label=noise)
    axes[0].set(xlabel='W [m/s^2]', ylabel='share of runs', title='reached / unsafe (continuous time)')
    axes[1].set(xlabel='W [m/s^2]', ylabel='median delay [s]', title='robust: arrival delay vs the exact run')
    axes[1].axhline(0.0, color='grey', lw=0.5)
    for c, marker in zip(('robust', 'trusting'), ('o', 's')):
        xs, ys = [], []
        for r in rows:
            if r['kind'] == 'wave' and r['controller'] == c and r.get('wave_hops'):
                for h, o in zip(json.loads(r['wave_hops']), json.loads(r['wave_onset_s'])):
                    if h and o is not None:
                        xs.append(h)
                        ys.append(o)
        axes[2].scatter(xs, ys, marker=marker, label=c, alpha=0.6)
    axes[2].set(xlabel='hops from the pushed drone', ylabel='onset [s] (> 1 cm off)', title='the wave of one push')
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)


def write_report(out: Path) -> None:
    """``summary.md``, ``findings.md`` and ``disturbance.png`` from ``out/runs.csv``."""
    rows = load_runs(out / 'runs.csv')
    write_text(out / 'summary.md', summary_markdown(rows))
    write_text(out / 'findings.md', findings_markdown(rows))
    if rows:
        figure(rows, out / 'disturbance.png')
