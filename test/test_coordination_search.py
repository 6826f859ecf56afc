"""The coordination layer's search compiled (core/coordination/pibt.py): the same verdicts and the same plans as the
numpy/Python search it replaced.

- The move rule's verdict against the numpy formula it was (written out here from segments.origin_distance and
  segments.segment_distances), bit for bit, on random pairs, lattice pairs and pairs whose required distance sits
  exactly on one of the rule's distances (and one float either side).
- Whole searches against the ones the Python generator made (test/data/coordination_plans.json, written by
  test/data/make_coordination_plans.py from the code of db949cc, on the cases of ``bench --search``): every
  attempt's status, search nodes and moves, the plan's positions to the bit, and its flight estimate.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from drone_density_ros.cli.search_bench import SEARCH_CASES, run_search
from drone_density_ros.core.coordination.lacam import joint_moves_valid
from drone_density_ros.core.segments import origin_distance, segment_distances

DATA = Path(__file__).resolve().parent / 'data'

TOL_M = 1e-9


def numpy_rule(a0, a1, b0, b1, need):
    """The move rule as the Python search computed it (lacam.joint_moves_valid of db949cc)."""
    a0, a1, b0, b1 = np.broadcast_arrays(*(np.asarray(v, float) for v in (a0, a1, b0, b1)))
    d0 = a0 - b0
    need_eff = np.minimum(np.broadcast_to(np.asarray(need, float), a0.shape[:-1]), np.linalg.norm(d0, axis=-1)) - TOL_M
    ok = np.array(origin_distance(d0, d0 + (a1 - a0) - (b1 - b0)) >= need_eff)
    both = np.flatnonzero(ok & np.any(a1 != a0, axis=-1) & np.any(b1 != b0, axis=-1))
    if both.size:
        x0, x1, y0, y1 = (v.reshape(-1, 3)[both] for v in (a0, a1, b0, b1))
        nb = need_eff.reshape(-1)[both]
        fine = ((origin_distance(x0 - y0, x1 - y0) >= nb) & (origin_distance(y0 - x1, y1 - x1) >= nb)) | \
            ((origin_distance(y0 - x0, y1 - x0) >= nb) & (origin_distance(x0 - y1, x1 - y1) >= nb))
        rest = np.flatnonzero(~fine)
        if rest.size:
            fine[rest] = segment_distances(x0[rest], x1[rest], y0[rest], y1[rest]) >= nb[rest]
        ok.reshape(-1)[both] = fine
    return ok


def _pairs(rng, m):
    """(a0, a1, b0, b1) (m, 3) each: random moves, lattice moves (one step of 26 or none), degenerate ones."""
    a0, b0 = rng.normal(size=(m, 3)) * 2.0, rng.normal(size=(m, 3)) * 2.0
    a1, b1 = a0 + rng.normal(size=(m, 3)), b0 + rng.normal(size=(m, 3))
    step = np.array([0.7332, 0.7332, 0.6875])                        # a lattice of uneven axes
    la0 = rng.integers(0, 9, size=(m, 3)) * step
    lb0 = la0 + rng.integers(-5, 6, size=(m, 3)) * step
    la1, lb1 = la0 + rng.integers(-1, 2, size=(m, 3)) * step, lb0 + rng.integers(-1, 2, size=(m, 3)) * step
    k = m // 4
    stay_a, stay_b = a0[:k].copy(), b0[k:2 * k].copy()
    a1d, b1d = a1.copy(), b1.copy()
    a1d[:k], b1d[k:2 * k] = stay_a, stay_b                           # one of the two stays
    b0p = a0.copy()
    b0p[:, 0] += 2.2                                                 # parallel and collinear moves
    b1p = b0p + (a1 - a0) * rng.choice([1.0, -1.0, 0.5], size=(m, 1))
    return [np.concatenate(parts) for parts in zip((a0, a1, b0, b1), (la0, la1, lb0, lb1), (a0, a1d, b0, b1d),
                                                   (a0, a1, b0p, b1p))]


def test_the_compiled_verdict_is_the_numpy_formula_bit_for_bit():
    rng = np.random.default_rng(7)
    a0, a1, b0, b1 = _pairs(rng, 4000)
    for need in (rng.uniform(0.0, 4.0, size=len(a0)), np.full(len(a0), 2.2), np.zeros(len(a0))):
        assert np.array_equal(joint_moves_valid(a0, a1, b0, b1, need), numpy_rule(a0, a1, b0, b1, need))
    # knife edges: the required distance exactly one of the distances the rule compares (+ its slack), and one
    # float either side, so any difference in the arithmetic shows as a flipped verdict
    d0 = a0 - b0
    edges = [origin_distance(d0, d0 + (a1 - a0) - (b1 - b0)), origin_distance(a0 - b0, a1 - b0),
             origin_distance(b0 - a1, b1 - a1), origin_distance(b0 - a0, b1 - a0), origin_distance(a0 - b1, a1 - b1),
             segment_distances(a0, a1, b0, b1)]
    flips = 0
    for edge in edges:
        for need in (edge + TOL_M, np.nextafter(edge + TOL_M, np.inf), np.nextafter(edge + TOL_M, -np.inf)):
            got, want = joint_moves_valid(a0, a1, b0, b1, need), numpy_rule(a0, a1, b0, b1, need)
            assert np.array_equal(got, want), np.flatnonzero(got != want)[:5]
            flips += int(np.sum(want != numpy_rule(a0, a1, b0, b1, np.nextafter(need, np.inf))))
    assert flips > 100          # the edges are real: a float more flips many verdicts


def test_the_verdict_broadcasts_as_the_smoothing_asks_it():
    rng = np.random.default_rng(11)
    chord = rng.normal(size=(6, 3))
    others = rng.normal(size=(6, 4, 3))
    need = rng.uniform(0.5, 1.5, size=4)
    got = joint_moves_valid(chord[:-1, None, :], chord[1:, None, :], others[:-1], others[1:], need)
    assert got.shape == (5, 4)
    want = numpy_rule(chord[:-1, None, :], chord[1:, None, :], others[:-1], others[1:], need)
    assert np.array_equal(got, want)


STORED = json.loads((DATA / 'coordination_plans.json').read_text())


@pytest.mark.parametrize('label, spec, seed, budget', SEARCH_CASES, ids=[s[0] for s in SEARCH_CASES])
def test_a_search_makes_the_plan_the_python_search_made(label, spec, seed, budget):
    got = run_search(spec, seed, budget)
    want = STORED[label]
    assert got['attempts'] == want['attempts']
    assert got['plan'] == want['plan']
    assert got['flight_s'] == want['flight_s']
    assert got['successors'] > 0 and got['wall_s'] > 0


def test_bench_search_prints_a_row_per_case_and_writes_them(tmp_path):
    """``bench --search`` as a user runs it: a row per case (N, wall time, successors, ms per successor, outcome),
    the same outcomes as the stored searches, the rows in --json; a bad --repeats is one line naming it."""
    import subprocess

    from rostest_util import exe
    out = tmp_path / 'search.json'
    res = subprocess.run([exe('bench'), '--search', '--json', str(out)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    rows = {line.split()[0]: line.split() for line in res.stdout.splitlines()[1:] if line.strip()}
    records = json.loads(out.read_text())
    assert [r['case'] for r in records] == [c[0] for c in SEARCH_CASES] == list(rows)
    for r in records:
        assert r['plan'] == STORED[r['case']]['plan'] and r['attempts'] == STORED[r['case']]['attempts']
        assert int(rows[r['case']][1]) == r['n'] and int(rows[r['case']][3]) == r['successors'] > 0
        assert (rows[r['case']][5:7] == ['plan', 'of']) == (r['plan'] is not None)
    bad = subprocess.run([exe('bench'), '--search', '--repeats', '0'], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and '--repeats' in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
