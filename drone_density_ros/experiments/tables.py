"""Experiment ``tables``: Tables 1 and 2 and the worked numbers of Sections 5.1-5.2, beside the paper.

Every value is computed by :mod:`drone_density_ros.core.bounds` (and the finite packing by
:mod:`drone_density_ros.core.packing`) and compared with the paper's printed text
(:mod:`.paper`) to the printed digit: ``match`` is true when the computed value, formatted
with the printed number of decimals (integers: floored, "N <= 22"), is the printed string.
Besides the tables' convention (delta3 with rho_dyn_jam) it reports Definition 2's
(theta3 with rho_dyn) and the constructive finite-domain packing lower bound.

Report folder: ``runs.csv`` (one row per computed quantity), ``summary.md``, ``findings.md``,
``tables_match.png``. No simulation runs, so ``--quick``, ``--workers`` and ``--seeds`` do
not change anything.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..core import bounds as B
from ..core.domain import Sphere, cube
from ..core.packing import best_packing
from . import paper
from .report import fmt, load_runs, md_table, write_csv, write_text
from .session import ExperimentOptions

__all__ = ['NAME', 'DESCRIPTION', 'COLUMNS', 'compute_rows', 'run']

NAME = 'tables'
DESCRIPTION = 'Tables 1-2 and Sections 5.1-5.2 computed by core.bounds beside the printed values'

COLUMNS = ('source', 'quantity', 'domain', 'radius_m', 'u_max_mps2', 'v_max_mps', 'computed', 'computed_text', 'printed',
           'match', 'note')

#: Domains of the paper and of the horizon sweep: label -> (domain, radii).
DOMAINS = {
    '[0,5]^3': (cube(5.0), (1.0, 1.5)),
    'sphere R=3.1': (Sphere((0.0, 0.0, 0.0), 3.1), (1.0, 1.5)),
    '[0,8]^3': (cube(8.0), (1.0,)),
    '[0,9]^3': (cube(9.0), paper.TABLE2_RADII),
}


def _decimals(text: str) -> int:
    return len(text.split('.')[1]) if '.' in text else 0


def _compare(value: float, printed: str | None, integer: bool = False) -> tuple[str, bool | None]:
    if integer:
        text = str(int(math.floor(value + 1e-12)))
    else:
        text = f'{value:.{_decimals(printed) if printed else 3}f}'
    return text, (None if printed is None else text == printed)


def _row(source, quantity, domain, r, u, v, value, printed=None, integer=False, note=''):
    text, match = _compare(value, printed, integer)
    return {'source': source, 'quantity': quantity, 'domain': domain, 'radius_m': r, 'u_max_mps2': u, 'v_max_mps': v,
            'computed': float(value), 'computed_text': text, 'printed': printed, 'match': match, 'note': note}


def _table_cells(source: str, domain: str, volume: float, r: float, u: float, v: float, printed) -> list[dict]:
    rho_p, n_p = printed
    return [
        _row(source, 'rho_dyn_jam_m', domain, r, u, v, B.rho_dyn_jam(r, v, u), rho_p, note='r + V^2/(4U) (Sec 5.2)'),
        _row(source, 'n_dyn_jam_tables', domain, r, u, v, B.dynamic_jamming_number_tables(volume, r, v, u), n_p,
             note='delta3 |Omega| / V(B_rho_dyn_jam)'),
        _row(source, 'rho_dyn_m', domain, r, u, v, B.rho_dyn(r, v, u), note='2r + V^2/U (Lemma 1)'),
        _row(source, 'n_dyn_jam_definition2', domain, r, u, v, B.dynamic_jamming_number_definition2(volume, r, v, u),
             note='theta3 |Omega| / V(B_rho_dyn) (Definition 2)'),
    ]


def compute_rows() -> list[dict]:
    """Every compared and reported quantity, one record each (the rows of ``runs.csv``)."""
    rows = []
    for (u, v), printed in paper.TABLE1.items():
        rows += _table_cells('Table 1', '[0,8]^3', 512.0, 1.0, u, v, printed)
    for (u, v), cols in paper.TABLE2.items():
        for r, printed in zip(paper.TABLE2_RADII, cols):
            rows += _table_cells('Table 2', '[0,9]^3', 729.0, r, u, v, printed)
    w = paper.WORKED_EXAMPLE
    vol, r, v, u = 125.0, 1.0, 2.5, 3.0
    rows += [
        _row('Section 5.1', 'packing_limit', '[0,5]^3', r, None, None, B.packing_number(vol, r), w['packing_limit'],
             integer=True, note='floor(delta3 |Omega| / V(B_r)) (Thm 1)'),
        _row('Section 5.2', 'rho_dyn_m', '[0,5]^3', r, u, v, B.rho_dyn(r, v, u), w['rho_dyn_m'], note='Lemma 1'),
        _row('Section 5.2', 'rho_dyn_jam_m', '[0,5]^3', r, u, v, B.rho_dyn_jam(r, v, u), w['rho_dyn_jam_m'],
             note='symmetric braking'),
        _row('Section 5.2', 'n_dyn_jam_tables', '[0,5]^3', r, u, v, B.dynamic_jamming_number_tables(vol, r, v, u),
             w['n_dyn_jam'], note='delta3 |Omega| / V(B_rho_dyn_jam)'),
        _row('Section 5.2', 'n_dyn_jam_definition2', '[0,5]^3', r, u, v, B.dynamic_jamming_number_definition2(vol, r, v, u),
             note='theta3 |Omega| / V(B_rho_dyn) (Definition 2)'),
        _row('Section 5.2', 'headway_min_s', '[0,5]^3', r, u, v, B.headway_min(r, v, u), note='2r/V + V/U (Lemma 2)'),
    ]
    for label, (domain, radii) in DOMAINS.items():
        for r in radii:
            printed = paper.PACKING_LIMITS.get((label, r))
            if printed is not None and label != '[0,5]^3':
                rows.append(_row('Tables 1-2 captions', 'packing_limit', label, r, None, None,
                                 B.packing_number(domain.volume, r), printed, integer=True,
                                 note='floor(delta3 |Omega| / V(B_r)) (Thm 1)'))
            elif printed is None:
                rows.append(_row('(not in the paper)', 'packing_number', label, r, None, None,
                                 B.packing_number(domain.volume, r), note='delta3 |Omega| / V(B_r) (Thm 1)'))
            pk = best_packing(domain, r)
            rows.append(_row('(not in the paper)', 'packing_finite_lower_bound', label, r, None, None, float(pk.count),
                             integer=True, note=f'{pk.method}, verified: {pk.verify(domain)}'))
            rows.append(_row('(not in the paper)', 'static_jamming_number', label, r, None, None,
                             B.static_jamming_number(domain.volume, r), note='theta3 |Omega| / V(B_2r) (Cor 1)'))
    return rows


def _index(rows):
    return {(r['source'], r['quantity'], r['domain'], r['radius_m'], r['u_max_mps2'], r['v_max_mps']): r for r in rows}


def _match_mark(row) -> str:
    return {True: 'yes', False: '**NO**', None: ''}[row['match']]


def summary_markdown(rows: list[dict]) -> str:
    """``summary.md``: the tables in the paper's layout with printed values and match columns."""
    ix = _index(rows)
    out = ['# Tables 1-2 and Sections 5.1-5.2: computed (core.bounds) vs printed', '',
           'rho_dyn_jam = r + V^2/(4U); N_dyn_jam = delta3 |Omega| / V(B_rho_dyn_jam) (the tables\' convention); '
           'Def. 2 = theta3 |Omega| / V(B_rho_dyn), rho_dyn = 2r + V^2/U. "match": equal to the printed digit.', '']
    for source, domain, radii in (('Table 1', '[0,8]^3', (1.0,)), ('Table 2', '[0,9]^3', paper.TABLE2_RADII)):
        out += [f'## {source}: {domain}', '']
        body = []
        for (u, v) in paper.TABLE1:
            for r in radii:
                rho = ix[(source, 'rho_dyn_jam_m', domain, r, u, v)]
                n = ix[(source, 'n_dyn_jam_tables', domain, r, u, v)]
                d2 = ix[(source, 'n_dyn_jam_definition2', domain, r, u, v)]
                rd = ix[(source, 'rho_dyn_m', domain, r, u, v)]
                body.append([fmt(u, 1), fmt(v, 1), fmt(r, 1), rho['computed_text'], rho['printed'], _match_mark(rho),
                             n['computed_text'], n['printed'], _match_mark(n), fmt(rd['computed'], 3), fmt(d2['computed'], 3)])
        out += [md_table(['U [m/s^2]', 'V [m/s]', 'r [m]', 'rho_dyn_jam', 'paper', 'match', 'N_dyn_jam (delta3)', 'paper',
                          'match', 'rho_dyn [m]', 'N Def. 2 (theta3, rho_dyn)'], body), '']
    out += ['## Sections 5.1-5.2: [0,5]^3, r = 1 m, V = 2.5 m/s, U = 3 m/s^2', '']
    body = [[r['source'], r['quantity'], r['computed_text'] if r['printed'] else fmt(r['computed'], 3), r['printed'] or '',
             _match_mark(r), r['note']] for r in rows if r['source'].startswith('Section')]
    out += [md_table(['source', 'quantity', 'computed', 'paper', 'match', 'formula'], body), '']
    out += ['## Packing: asymptotic (Theorem 1) vs constructive finite-domain lower bound', '']
    body = []
    for label, (_domain, radii) in DOMAINS.items():
        for r in radii:
            asym = next(x for x in rows if x['domain'] == label and x['radius_m'] == r
                        and x['quantity'] in ('packing_limit', 'packing_number'))
            fin = ix[('(not in the paper)', 'packing_finite_lower_bound', label, r, None, None)]
            jam = ix[('(not in the paper)', 'static_jamming_number', label, r, None, None)]
            body.append([label, fmt(r, 1), fmt(asym['computed'], 2), str(int(math.floor(asym['computed'] + 1e-12))),
                         asym['printed'] or '', _match_mark(asym), fin['computed_text'], fin['note'], fmt(jam['computed'], 2)])
    out += [md_table(['domain', 'r [m]', 'delta3|Omega|/V(B_r)', 'N <=', 'paper', 'match', 'finite lower bound', 'method',
                      'static jam theta3|Omega|/V(B_2r)'], body)]
    return '\n'.join(out)


def findings_markdown(rows: list[dict]) -> str:
    """``findings.md``: what agrees with the paper and what does not, generated from the rows."""
    out = ['# Findings: tables', '']
    compared = [r for r in rows if r['match'] is not None]
    for source in ('Table 1', 'Table 2', 'Tables 1-2 captions', 'Section 5.1', 'Section 5.2'):
        sel = [r for r in compared if r['source'] == source]
        ok = sum(1 for r in sel if r['match'])
        out.append(f'- {source}: {ok}/{len(sel)} printed values reproduced to the digit.')
    bad = [r for r in compared if not r['match']]
    out.append(f'- Mismatches: {len(bad)}.' + ''.join(
        f' {r["source"]} {r["quantity"]} (r={r["radius_m"]}, U={r["u_max_mps2"]}, V={r["v_max_mps"]}): computed '
        f'{r["computed_text"]}, printed {r["printed"]}.' for r in bad))
    ix = _index(rows)
    t = ix[('Section 5.2', 'n_dyn_jam_tables', '[0,5]^3', 1.0, 3.0, 2.5)]
    d2 = ix[('Section 5.2', 'n_dyn_jam_definition2', '[0,5]^3', 1.0, 3.0, 2.5)]
    out.append(f'- Two conventions for the dynamic jamming number in the [0,5]^3 example: the tables\' delta3 with '
               f'rho_dyn_jam gives {fmt(t["computed"], 2)}; Definition 2\'s theta3 with rho_dyn = '
               f'{fmt(ix[("Section 5.2", "rho_dyn_m", "[0,5]^3", 1.0, 3.0, 2.5)]["computed"], 2)} m gives '
               f'{fmt(d2["computed"], 3)}, i.e. {fmt(t["computed"] / d2["computed"], 1)} times fewer drones.')
    sel = [(ix[('Table 1', 'n_dyn_jam_tables', '[0,8]^3', 1.0, u, v)], ix[('Table 1', 'n_dyn_jam_definition2', '[0,8]^3', 1.0,
                                                                        u, v)]) for (u, v) in paper.TABLE1]
    below_one = sum(1 for _, d in sel if d['computed'] < 1.0)
    top = max((d for _, d in sel), key=lambda d: d['computed'])
    out.append(f'- Table 1 under Definition 2 (theta3, rho_dyn): {below_one}/{len(sel)} rows give fewer than one drone; '
               f'largest {fmt(top["computed"], 2)} (U={top["u_max_mps2"]:g}, V={top["v_max_mps"]:g}) against '
               f'{fmt(max(n["computed"] for n, _ in sel), 1)} in the tables\' convention.')
    for label, (_, radii) in DOMAINS.items():
        for r in radii:
            asym = next(x for x in rows if x['domain'] == label and x['radius_m'] == r
                        and x['quantity'] in ('packing_limit', 'packing_number'))
            fin = ix[('(not in the paper)', 'packing_finite_lower_bound', label, r, None, None)]
            balls = 'ball fits' if fin['computed_text'] == '1' else 'balls fit'
            out.append(f'- Finite packing {label}, r = {r:g} m: at least {fin["computed_text"]} {balls} inside the domain '
                       f'({fin["note"]}); the asymptotic Theorem 1 number is {fmt(asym["computed"], 2)} '
                       f'(ratio {fmt(fin["computed"] / asym["computed"], 2)}).')
    cube8_u3v35 = ix[('Table 1', 'n_dyn_jam_tables', '[0,8]^3', 1.0, 3.0, 3.5)]
    fig = paper.FIGURE7[('cube8', 1.0, 3.0, 3.5)][0]
    out.append(f'- Figure 7a lists {fig} expected drones for (U=3, V=3.5) where Table 1 prints {cube8_u3v35["printed"]} '
               f'(computed {cube8_u3v35["computed_text"]}; floor {int(math.floor(cube8_u3v35["computed"]))}).')
    return '\n'.join(out)


def figure(rows: list[dict], path: Path) -> None:
    """``tables_match.png``: computed vs printed N_dyn_jam, and Definition 2's values beside them."""
    from .figures import plot_table_match

    plot_table_match(rows, path)


def run(options: ExperimentOptions) -> Path:
    """Compute, compare and write the report folder; returns it."""
    out = Path(options.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / 'runs.csv', compute_rows(), COLUMNS)
    rows = load_runs(out / 'runs.csv')
    for r in rows:  # back to the in-memory types: printed values are text, absent u/v are None
        r['printed'] = None if r['printed'] in (None, '') else str(r['printed'])
    write_text(out / 'summary.md', summary_markdown(rows))
    write_text(out / 'findings.md', findings_markdown(rows))
    figure(rows, out / 'tables_match.png')
    return out
