"""The paper's numbers (Sections 5.1, 5.2, Tables 1 and 2) and properties of the bounds."""

import math

import numpy as np
import pytest

from drone_density_ros.core import bounds as B
from drone_density_ros.core.domain import Sphere, cube
from drone_density_ros.core.segments import segment_distances

# Table 1 of the paper: [0,8]^3, r_s = 1 m: (U, V) -> (rho_dyn_jam as printed, N_dyn_jam as printed).
TABLE1 = {
    (1.0, 1.0): ('1.250', '46.3'), (1.0, 2.5): ('2.562', '5.4'), (1.0, 3.5): ('4.062', '1.3'), (1.0, 5.0): ('7.250', '0.2'),
    (3.0, 1.0): ('1.083', '71.2'), (3.0, 2.5): ('1.521', '25.7'), (3.0, 3.5): ('2.021', '11.0'), (3.0, 5.0): ('3.083', '3.1'),
    (5.0, 1.0): ('1.050', '78.2'), (5.0, 2.5): ('1.312', '40.0'), (5.0, 3.5): ('1.613', '21.6'), (5.0, 5.0): ('2.250', '7.9'),
}
# Table 2 of the paper: [0,9]^3, r_s = 1.0, 1.5, 2.0 m.
TABLE2 = {
    (1.0, 1.0): [('1.250', '66.0'), ('1.750', '24.0'), ('2.250', '11.3')],
    (1.0, 2.5): [('2.562', '7.7'), ('3.062', '4.5'), ('3.562', '2.9')],
    (1.0, 3.5): [('4.062', '1.9'), ('4.562', '1.4'), ('5.062', '1.0')],
    (1.0, 5.0): [('7.250', '0.3'), ('7.750', '0.3'), ('8.250', '0.2')],
    (3.0, 1.0): [('1.083', '101.4'), ('1.583', '32.5'), ('2.083', '14.3')],
    (3.0, 2.5): [('1.521', '36.6'), ('2.021', '15.6'), ('2.521', '8.0')],
    (3.0, 3.5): [('2.021', '15.6'), ('2.521', '8.0'), ('3.021', '4.7')],
    (3.0, 5.0): [('3.083', '4.4'), ('3.583', '2.8'), ('4.083', '1.9')],
    (5.0, 1.0): [('1.050', '111.3'), ('1.550', '34.6'), ('2.050', '15.0')],
    (5.0, 2.5): [('1.312', '57.0'), ('1.812', '21.6'), ('2.312', '10.4')],
    (5.0, 3.5): [('1.613', '30.7'), ('2.112', '13.7'), ('2.612', '7.2')],
    (5.0, 5.0): [('2.250', '11.3'), ('2.750', '6.2'), ('3.250', '3.8')],
}


def test_section_5_1_packing_limit():
    n = B.packing_number(125.0, 1.0)
    assert math.floor(n) == 22
    assert n == pytest.approx(125 / (4 / 3 * math.sqrt(18)))  # Section 5.1: 125 / ((4/3) sqrt 18)


def test_section_5_2_worked_numbers():
    assert f'{B.rho_dyn(1.0, 2.5, 3.0):.2f}' == '4.08'
    assert f'{B.rho_dyn_jam(1.0, 2.5, 3.0):.2f}' == '1.52'
    assert f'{B.dynamic_jamming_number_tables(125.0, 1.0, 2.5, 3.0):.2f}' == '6.28'


@pytest.mark.parametrize('uv', sorted(TABLE1))
def test_table1_rows(uv):
    u, v = uv
    rho, n = TABLE1[uv]
    assert f'{B.rho_dyn_jam(1.0, v, u):.3f}' == rho
    assert f'{B.dynamic_jamming_number_tables(512.0, 1.0, v, u):.1f}' == n


@pytest.mark.parametrize('uv', sorted(TABLE2))
def test_table2_rows(uv):
    u, v = uv
    for r, (rho, n) in zip((1.0, 1.5, 2.0), TABLE2[uv]):
        assert f'{B.rho_dyn_jam(r, v, u):.3f}' == rho
        assert f'{B.dynamic_jamming_number_tables(729.0, r, v, u):.1f}' == n


@pytest.mark.parametrize('volume,radius,limit', [(512.0, 1.0, 90), (729.0, 1.0, 128), (729.0, 1.5, 38), (729.0, 2.0, 16)])
def test_static_packing_limits_of_the_tables(volume, radius, limit):
    assert math.floor(B.packing_number(volume, radius)) == limit


def test_constants():
    assert B.DELTA3 == pytest.approx(0.74048, abs=1e-5)
    assert B.THETA3 == pytest.approx(1.46350, abs=1e-5)


def test_definition2_uses_theta3_and_lemma1_radius():
    vol, r, v, u = 125.0, 1.0, 2.5, 3.0
    expected = B.THETA3 * vol / B.ball_volume(2 * r + v * v / u)
    assert B.dynamic_jamming_number_definition2(vol, r, v, u) == pytest.approx(expected)
    alt = B.dynamic_jamming_number_definition2(vol, r, v, u, exclusion='rho_dyn_jam')
    assert alt / B.dynamic_jamming_number_tables(vol, r, v, u) == pytest.approx(B.THETA3 / B.DELTA3)
    with pytest.raises(ValueError, match='exclusion'):
        B.dynamic_jamming_number_definition2(vol, r, v, u, exclusion='bogus')


def test_static_jam_fraction_of_packing_matches_remark_1():
    # Remark 1: N_jam(static) / N_pack = (theta3 / delta3) / 8.
    ratio = B.static_jamming_number(1000.0, 1.0) / B.packing_number(1000.0, 1.0)
    assert ratio == pytest.approx(B.THETA3 / B.DELTA3 / 8)


rng = np.random.default_rng(1)
PARAMS = [(float(rng.uniform(0.3, 3)), float(rng.uniform(0.5, 6)), float(rng.uniform(0.5, 8))) for _ in range(60)]


@pytest.mark.parametrize('r,v,u', PARAMS)
def test_monotonicity_as_the_paper_states(r, v, u):
    vol = 729.0
    eps = 1.05
    # Larger r: fewer drones fit, larger exclusion radii, fewer lanes (Sec 4.6).
    assert B.packing_number(vol, r * eps) < B.packing_number(vol, r)
    assert B.rho_dyn(r * eps, v, u) > B.rho_dyn(r, v, u)
    assert B.dynamic_jamming_number_tables(vol, r * eps, v, u) < B.dynamic_jamming_number_tables(vol, r, v, u)
    assert B.cut_set_capacity(25.0, r * eps) < B.cut_set_capacity(25.0, r)
    # Higher speed without more acceleration inflates the exclusion radius and lowers the jam number.
    assert B.rho_dyn_jam(r, v * eps, u) > B.rho_dyn_jam(r, v, u)
    assert B.dynamic_jamming_number_tables(vol, r, v * eps, u) < B.dynamic_jamming_number_tables(vol, r, v, u)
    # More acceleration shrinks the inflation and shortens the headway.
    assert B.rho_dyn(r, v, u * eps) < B.rho_dyn(r, v, u)
    assert B.headway_min(r, v, u * eps) < B.headway_min(r, v, u)
    assert B.dynamic_jamming_number_definition2(vol, r, v, u * eps) > B.dynamic_jamming_number_definition2(vol, r, v, u)
    # Longer horizons never shrink the conflict budget.
    ks = [B.kappa(h, 0.1, r, v, u) for h in range(1, 60)]
    assert ks == sorted(ks)


def test_headway_throughput_and_kappa_closed_forms():
    h = B.headway_min(1.0, 2.5, 3.0)
    assert h == pytest.approx(2 / 2.5 + 2.5 / 3)
    assert B.cut_set_capacity(25.0, 1.0) == pytest.approx(25 / math.pi)
    assert B.throughput_bound(25.0, 1.0, 2.5, 3.0) == pytest.approx(25 / math.pi / h)
    assert B.kappa(5, 0.1, 1.0, 2.5, 3.0) == 0          # 0.5 s < 1.633 s
    assert B.kappa(17, 0.1, 1.0, 2.5, 3.0) == 1         # 1.7 s
    assert B.kappa(33, 0.1, 1.0, 2.5, 3.0) == 2         # 3.3 s >= 2 h = 3.267 s
    assert B.statistical_threshold(125.0, 1.0, 2, 0.5) == pytest.approx(2 * 125 / (0.5 * B.ball_volume(2.0)))
    with pytest.raises(ValueError, match='horizon'):
        B.kappa(0, 0.1, 1.0, 2.5, 3.0)


def test_conflict_graph_head_on_and_parallel():
    # Head-on along x: the tubes overlap; two far parallel lanes do not.
    p = np.array([[0.0, 0, 0], [10.0, 0, 0], [0.0, 5, 0], [10.0, 5, 0]])
    g = np.array([[10.0, 0, 0], [0.0, 0, 0], [10.0, 5.0, 0], [0.0, 5.0, 0]])
    adj = B.conflict_graph(p, g, 1.0, v_max=2.5, horizon=40, dt=0.1)   # 4 s at 2.5 m/s = 10 m of reach
    assert adj[0, 1] and adj[2, 3]
    assert not adj[0, 2] and not adj[1, 3] and not adj[0, 3]
    assert B.max_degree(adj) == 1
    assert B.horizon_infeasible(adj, 0) and not B.horizon_infeasible(adj, 1)
    # A short window cuts the tubes so the head-on pair 10 m apart no longer meets.
    short = B.conflict_graph(p, g, 1.0, v_max=2.5, horizon=5, dt=0.1)   # 1.25 m reach each
    assert not short.any()
    assert (adj == adj.T).all() and not adj.diagonal().any()


def test_segment_distance_against_brute_force():
    rng = np.random.default_rng(7)
    a0, a1, b0, b1 = (rng.normal(size=(200, 3)) for _ in range(4))
    b1[:40] = b0[:40]                     # point segments (a drone at its goal): the case the old version got wrong
    a1[40:60] = a0[40:60]
    got = segment_distances(a0, a1, b0, b1)
    s = np.linspace(0, 1, 201)
    for k in list(range(0, 60, 3)) + list(range(60, 200, 17)):
        pa = a0[k] + s[:, None] * (a1[k] - a0[k])
        pb = b0[k] + s[:, None] * (b1[k] - b0[k])
        brute = np.linalg.norm(pa[:, None] - pb[None], axis=-1).min()
        assert got[k] <= brute + 1e-12
        assert got[k] >= brute - 0.02


def test_covered_fraction_full_and_empty():
    d = cube(5.0)
    pts = B.cover_points(d, 12)
    assert B.covered_fraction(pts, d.center[None], 5.0) == 1.0            # one ball of radius 5 covers [0,5]^3
    assert B.covered_fraction(pts, d.center[None], 0.1) < 0.01
    assert B.covered_fraction(pts, np.zeros((0, 3)), 1.0) == 0.0


def test_covered_fractions_of_several_radii_in_one_pass_equal_one_by_one():
    rng = np.random.default_rng(3)
    pts = B.cover_points(cube(6.0), 10)
    centres = rng.uniform(0, 6, (9, 3))
    per_centre = rng.uniform(0.5, 2.0, 9)
    radii = (2.0, per_centre, 1.25)
    brute = [float(np.mean([(np.linalg.norm(centres - p, axis=1) <= np.broadcast_to(r, (9,))).any() for p in pts]))
             for r in radii]
    assert B.covered_fraction(pts, centres, *radii) == pytest.approx(tuple(brute), abs=0.0)
    assert [B.covered_fraction(pts, centres, r) for r in radii] == list(B.covered_fraction(pts, centres, *radii))
    assert B.covered_fraction(pts, np.zeros((0, 3)), 1.0, 2.0) == (0.0, 0.0)


def test_conflict_constant_estimate_is_positive_and_seeded():
    d = cube(8.0)
    c1 = B.estimate_conflict_constant(d, 1.0, 2.5, 20, 0.1, n_drones=10, samples=20, seed=3)
    c2 = B.estimate_conflict_constant(d, 1.0, 2.5, 20, 0.1, n_drones=10, samples=20, seed=3)
    assert c1 == c2 and c1 > 0


def test_bounds_report_gathers_everything():
    rep = B.bounds_report(cube(5.0), 1.0, 2.5, 3.0, 5, 0.1, n_drones=6)
    assert rep.packing_number_floor == 22
    assert f'{rep.dynamic_jamming_number:.2f}' == '6.28'
    assert rep.packing_finite_lower_bound >= 14
    assert rep.packing_finite_lower_bound < rep.packing_number
    assert rep.kappa == 0
    text = '\n'.join(rep.lines())
    for needle in ('Thm 1', 'Cor 1', 'Lemma 1', 'Tables 1-2', 'Def 2', 'Lemma 2', 'Lemma 3', 'Cor 2', 'Thm 4'):
        assert needle in text
    sph = B.bounds_report(Sphere((0, 0, 0), 3.1), 1.0, 2.5, 3.0, finite_packing=False)
    assert sph.volume_m3 == pytest.approx(4 / 3 * math.pi * 3.1 ** 3)
    assert sph.packing_finite_lower_bound is None


@pytest.mark.parametrize('bad', [0.0, -1.0, float('nan'), float('inf')])
def test_bounds_refuse_non_positive_inputs(bad):
    with pytest.raises(ValueError, match='radius'):
        B.packing_number(100.0, bad)
    with pytest.raises(ValueError, match='u_max'):
        B.rho_dyn(1.0, 2.0, bad)
