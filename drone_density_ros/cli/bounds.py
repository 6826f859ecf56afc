"""``ros2 run drone_density_ros bounds``: every density bound of the paper for an airspace.

Without options it prints the paper's worked example ([0,5]^3, r = 1, V = 2.5, U = 3,
Sections 5.1-5.2). ``--table`` prints Tables 1 and 2 (or the same layout for a given
domain and radii), ``--json`` machine-readable output, ``--scenario`` the bounds for a
scenario file.
"""

from __future__ import annotations

import argparse
import sys

from ..core import bounds as B
from ..core.domain import Sphere, cube
from ..core.scenario import load_scenario
from ..core.config_checks import ConfigError, expect_number
from ..core.limits import MAX_LENGTH_M, MIN_LENGTH_M
from .common import cli_main, dump_json

#: The (U_max, V_max) rows of Tables 1 and 2 [m/s^2, m/s].
PAPER_TABLE_ROWS = [(u, v) for u in (1.0, 3.0, 5.0) for v in (1.0, 2.5, 3.5, 5.0)]
#: Rows highlighted in the paper (used in the validation experiments of Figure 7).
TABLE1_VALIDATION_ROWS = [(1.0, 5.0), (5.0, 5.0), (3.0, 3.5), (5.0, 3.5), (3.0, 2.5)]


def table_rows(volume: float, radii: list[float], rows=PAPER_TABLE_ROWS) -> list[dict]:
    """One record per (U, V) row: rho_dyn_jam and N_dyn_jam (Tables 1-2 convention) per radius."""
    out = []
    for u, v in rows:
        rec = {'u_max': u, 'v_max': v, 'columns': []}
        for r in radii:
            rec['columns'].append({'radius': r, 'rho_dyn_jam': B.rho_dyn_jam(r, v, u),
                                   'n_dyn_jam': B.dynamic_jamming_number_tables(volume, r, v, u),
                                   'n_dyn_jam_theta3': B.dynamic_jamming_number_definition2(
                                       volume, r, v, u, exclusion='rho_dyn_jam')})
        out.append(rec)
    return out


def format_table(title: str, volume: float, radii: list[float], rows) -> str:
    """Text in the layout of Tables 1 and 2 (rho to 3 decimals, N to 1, as printed)."""
    packs = ', '.join(f'N = {int(B.packing_number(volume, r))} for r_s = {r:g} m' for r in radii)
    head = '  '.join(f'{"rho_dyn_jam [m]":>15} {"N_dyn_jam":>9}' for _ in radii)
    lines = [title, f'static packing limit: {packs}', f'{"U_max, V_max":>12}  ' + head]
    for rec in rows:
        cols = '  '.join(f'{c["rho_dyn_jam"]:>15.3f} {c["n_dyn_jam"]:>9.1f}' for c in rec['columns'])
        lines.append(f'{rec["u_max"]:>5.1f}, {rec["v_max"]:>4.1f}  ' + cols)
    return '\n'.join(lines)


def worked_example() -> dict:
    """Sections 5.1 and 5.2 for [0,5]^3, r = 1, V = 2.5, U = 3."""
    vol, r, v, u = 125.0, 1.0, 2.5, 3.0
    return {'packing_number': B.packing_number(vol, r), 'packing_limit': int(B.packing_number(vol, r)),
            'rho_dyn_m': B.rho_dyn(r, v, u), 'rho_dyn_jam_m': B.rho_dyn_jam(r, v, u),
            'n_dyn_jam': B.dynamic_jamming_number_tables(vol, r, v, u)}


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``bounds``."""
    p = argparse.ArgumentParser(
        prog='bounds', description=__doc__.split('\n\n')[0].replace('``', ''),
        epilog='Examples: bounds --table | bounds --side 8 --v-max 2.5 --u-max 3 | '
               'bounds --scenario config/default.yaml --json')
    p.add_argument('--scenario', metavar='FILE', help='take domain, radius, limits and horizon from a scenario file')
    p.add_argument('--domain', choices=['cube', 'sphere'], default='cube', help='airspace shape (default cube)')
    p.add_argument('--side', type=float, default=5.0, help='cube side L [m] for [0,L]^3 (default 5)')
    p.add_argument('--sphere-radius', type=float, default=3.1, help='sphere radius [m] (default 3.1)')
    p.add_argument('--radius', type=float, action='append', help='safety radius r [m] (default 1; repeat for --table)')
    p.add_argument('--v-max', type=float, default=2.5, help='speed limit V [m/s] (default 2.5)')
    p.add_argument('--u-max', type=float, default=3.0, help='acceleration limit U [m/s^2] (default 3)')
    p.add_argument('--horizon', type=int, default=5, help='MPC horizon H [steps] (default 5)')
    p.add_argument('--dt', type=float, default=0.1, help='step [s] (default 0.1)')
    p.add_argument('--cut-area', type=float, help='area of the separating surface S [m^2] (default: mid-plane)')
    p.add_argument('--conflict-constant', type=float, default=B.DEFAULT_CONFLICT_CONSTANT,
                   help='c of Corollary 2 (default 1)')
    p.add_argument('--table', action='store_true', help="Tables 1 and 2 of the paper (or that layout for --side/--radius)")
    p.add_argument('--no-finite', action='store_true', help='skip the constructive finite-domain packing')
    p.add_argument('--json', action='store_true', help='print JSON instead of text')
    return p


def _check_positive(args) -> None:
    """Every number within the limits a scenario has (:mod:`..core.limits`); ``ConfigError`` names the flag."""
    for name in ('side', 'sphere_radius', 'v_max', 'u_max', 'dt'):
        if not getattr(args, name) > 0:
            raise ConfigError('--' + name.replace('_', '-'), f'must be positive, got {getattr(args, name)}')
    for name in ('side', 'sphere_radius', 'v_max', 'u_max'):
        expect_number(getattr(args, name), '--' + name.replace('_', '-'), minimum=MIN_LENGTH_M, maximum=MAX_LENGTH_M)
    expect_number(args.dt, '--dt', maximum=10.0)
    for r in args.radius or []:
        if not r > 0:
            raise ConfigError('--radius', f'must be positive, got {r}')
        expect_number(r, '--radius', minimum=MIN_LENGTH_M, maximum=MAX_LENGTH_M)
    if args.horizon < 1:
        raise ConfigError('--horizon', f'must be >= 1, got {args.horizon}')


@cli_main
def main(argv) -> int:
    """Run ``bounds`` with ``argv``; returns the exit status."""
    args = build_parser().parse_args(argv)
    _check_positive(args)
    if args.table:
        return _tables(args)
    if args.scenario:
        sc = load_scenario(args.scenario)
        radii = sc.radii
        rep = B.bounds_report(sc.domain, float(radii.max()), sc.v_max, sc.u_max, sc.mpc.horizon, sc.dt,
                              n_drones=sc.n, finite_packing=not args.no_finite,
                              conflict_constant=args.conflict_constant, cut_surface_area=args.cut_area)
        if radii.min() != radii.max():
            rep.notes.append(f'heterogeneous radii {radii.min():g}..{radii.max():g} m: bounds use the largest.')
        title = f'scenario {sc.name}'
    else:
        domain = cube(args.side) if args.domain == 'cube' else Sphere((0.0, 0.0, 0.0), args.sphere_radius)
        r = (args.radius or [1.0])[0]
        rep = B.bounds_report(domain, r, args.v_max, args.u_max, args.horizon, args.dt,
                              finite_packing=not args.no_finite, conflict_constant=args.conflict_constant,
                              cut_surface_area=args.cut_area)
        title = 'bounds'
    if args.json:
        dump_json(rep.to_dict(), sys.stdout)
    else:
        print(f'{title} (paper: Drones 2026, 10, 139, Sections 4-5)')
        print('\n'.join(rep.lines()))
    return 0


def _tables(args) -> int:
    custom = args.radius is not None or args.side != 5.0 or args.scenario
    if custom:
        if args.scenario:
            sc = load_scenario(args.scenario)
            volume, radii, label = sc.domain.volume, sorted(set(sc.radii.tolist())), sc.name
        else:
            volume, radii, label = cube(args.side).volume, args.radius or [1.0], f'[0,{args.side:g}]^3'
        tables = [(f'Dynamic exclusion radius and jamming number for {label}', volume, radii)]
    else:
        tables = [('Table 1: cubic domain [0,8]^3, r_s = 1 m', 512.0, [1.0]),
                  ('Table 2: cubic domain [0,9]^3, r_s = 1.0, 1.5, 2.0 m', 729.0, [1.0, 1.5, 2.0])]
    if args.json:
        dump_json([{'title': t, 'volume_m3': v, 'radii_m': rs,
                    'static_packing_limit': [int(B.packing_number(v, r)) for r in rs],
                    'rows': table_rows(v, rs)} for t, v, rs in tables], sys.stdout)
        return 0
    for t, v, rs in tables:
        print(format_table(t, v, rs, table_rows(v, rs)))
        print()
    if not custom:
        w = worked_example()
        print('Worked example [0,5]^3, r = 1 m, V = 2.5 m/s, U = 3 m/s^2:')
        print(f'  Section 5.1: N <= {w["packing_limit"]}  (delta3|Omega|/V(B_r) = {w["packing_number"]:.2f})')
        print(f'  Section 5.2: rho_dyn = {w["rho_dyn_m"]:.2f} m, rho_dyn_jam = {w["rho_dyn_jam_m"]:.2f} m, '
              f'N_dyn_jam = {w["n_dyn_jam"]:.2f}')
    return 0


entry = main.entry

if __name__ == '__main__':
    entry()
