"""``bench --fuzz K``: K random scenarios through the headless closed loop, checked in continuous time.

Each scenario is drawn from a seed (``--seed`` + k): a cube (side 4-14 m) or a sphere (radius
2.5-7 m), N from 2 to 60 (most below 15), one radius or mixed radii (0.3-1.5 m), V and U from 1 to
5, dt 0.05-0.2 s, H from 3 to 8, generator ``random``, ``antipodal``, ``crossing`` or
``opposite_faces``, default controller settings, a simulated time limit of 15 s. A scenario the
loader refuses (the population does not fit, or cannot be placed) is counted as
``not_placeable``, never run. Every run's minima come from :func:`..core.metrics.closed_loop_margins`
(the exact continuous-time minimum over every step of every pair and ball); a run with a
separation or airspace violation is written to ``OUT/violations/<seed>.yaml`` to replay.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

__all__ = ['fuzz_scenario_dict', 'fuzz_run', 'run_fuzz']

GENERATORS = ('random', 'antipodal', 'crossing', 'opposite_faces')


def fuzz_scenario_dict(seed: int) -> dict:
    """The YAML form of fuzz scenario ``seed`` (see the module docstring)."""
    rng = np.random.default_rng(seed)
    sphere = rng.random() < 0.3
    dom = ({'type': 'sphere', 'radius': float(rng.uniform(2.5, 7.0))} if sphere
           else {'type': 'cube', 'side': float(rng.uniform(4.0, 14.0))})
    n = int(min(60, 2 + rng.geometric(0.12)))
    drones = {'count': n, 'generator': str(rng.choice(GENERATORS)), 'seed': int(rng.integers(0, 1_000_000))}
    if rng.random() < 0.5:
        drones['radius'] = float(rng.uniform(0.3, 1.5))
    else:
        drones['radii'] = [float(r) for r in rng.uniform(0.3, 1.5, n)]
    return {'name': f'fuzz_{seed}', 'domain': dom, 'v_max': float(rng.uniform(1.0, 5.0)),
            'u_max': float(rng.uniform(1.0, 5.0)), 'dt': float(rng.choice([0.05, 0.1, 0.1, 0.2])),
            'drones': drones, 'mpc': {'horizon': int(rng.integers(3, 9))}, 'run': {'time_limit_s': 15.0}}


def fuzz_run(seed: int) -> dict:
    """Run fuzz scenario ``seed``: its record (outcome, N, steps, minima, violations, wall time)."""
    from ..core.config_checks import ConfigError
    from ..core.engine import simulate
    from ..core.scenario import scenario_from_dict

    spec = fuzz_scenario_dict(seed)
    rec = {'seed': seed, 'n': spec['drones']['count'], 'domain': spec['domain']['type']}
    try:
        sc = scenario_from_dict(spec)
    except ConfigError as exc:
        return {**rec, 'outcome': 'not_placeable', 'reason': str(exc)}
    t0 = time.perf_counter()
    s = simulate(sc).summary()
    return {**rec, 'outcome': s['outcome'], 'steps': s['steps'], 'violations': s['violations'],
            'airspace_violations': s['airspace_violations'], 'min_separation_margin_m': s['min_separation_margin_m'],
            'min_separation_margin_ct_m': s['min_separation_margin_ct_m'],
            'min_clearance_margin_ct_m': s['min_clearance_margin_ct_m'], 'fallbacks': s['fallbacks'],
            'tick0_status': next(iter(s['statuses']), None), 'step_ms_p95': s['step_ms_p95'],
            'wall_s': time.perf_counter() - t0}


def run_fuzz(count: int, seed: int = 0, workers: int = 2, out: str | None = None, stream=None) -> tuple[list, int]:
    """Run ``count`` fuzz scenarios on ``workers`` processes; print progress and the distribution to ``stream``.

    Returns (records, exit code): 1 when any run violated separation or the airspace in continuous time.
    """
    import sys

    import yaml

    stream = stream or sys.stdout
    out_dir = Path(out) if out else None
    records, t0 = [], time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        for k, rec in enumerate(pool.map(fuzz_run, range(seed, seed + count), chunksize=1), start=1):
            records.append(rec)
            bad = rec.get('violations', 0) or rec.get('airspace_violations', 0)
            if bad and out_dir is not None:
                (out_dir / 'violations').mkdir(parents=True, exist_ok=True)
                path = out_dir / 'violations' / f"{rec['seed']}.yaml"
                path.write_text(yaml.safe_dump(fuzz_scenario_dict(rec['seed']), sort_keys=False))
                rec['scenario_file'] = str(path)
            if bad:
                print(f"VIOLATION seed {rec['seed']}: {rec}", file=stream, flush=True)
            if k % 50 == 0 or k == count:
                print(f'  {k}/{count} runs, {time.perf_counter() - t0:.0f} s', file=stream, flush=True)
    ran = [r for r in records if r['outcome'] != 'not_placeable']
    outcomes = Counter(r['outcome'] for r in records)
    viol = sum(1 for r in ran if r['violations'])
    air = sum(1 for r in ran if r['airspace_violations'])
    tick0 = sum(1 for r in ran if r['tick0_status'] == 'infeasible')

    def smallest(key):
        vals = [r[key] for r in ran if r.get(key) is not None and math.isfinite(r[key])]
        return min(vals) if vals else float('nan')

    print(f'\nfuzz: {count} scenarios (seeds {seed}..{seed + count - 1}), {len(ran)} run, '
          f'{time.perf_counter() - t0:.0f} s wall on {workers} workers', file=stream)
    print('outcomes: ' + ', '.join(f'{k} {v}' for k, v in sorted(outcomes.items())), file=stream)
    print(f'N: {min((r["n"] for r in ran), default=0)}-{max((r["n"] for r in ran), default=0)}, '
          f'median {int(np.median([r["n"] for r in ran])) if ran else 0}; '
          f'spheres {sum(r["domain"] == "sphere" for r in ran)}', file=stream)
    print(f'continuous-time violations: separation in {viol} runs, airspace in {air} runs; '
          f'infeasible at tick 0: {tick0}', file=stream)
    print(f'smallest margins: separation {smallest("min_separation_margin_ct_m"):+.3e} m between the samples '
          f'({smallest("min_separation_margin_m"):+.3e} m at them), airspace {smallest("min_clearance_margin_ct_m"):+.3e} m',
          file=stream)
    return records, 1 if (viol or air or tick0) else 0
