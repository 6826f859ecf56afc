"""Constructive finite-domain packings: verified, and a lower bound below the asymptotic number."""

import numpy as np
import pytest

from drone_density_ros.core import bounds as B
from drone_density_ros.core.domain import Sphere, cube
from drone_density_ros.core.packing import best_packing, greedy_fill, lattice_packing, verify_packing

CASES = [(cube(5.0), 1.0), (cube(8.0), 1.0), (cube(9.0), 1.5), (cube(9.0), 2.0), (Sphere((0, 0, 0), 3.1), 1.0),
         (cube(6.0), 0.7)]


@pytest.mark.parametrize('domain,radius', CASES)
def test_packing_is_verified_and_below_asymptotic(domain, radius):
    pk = best_packing(domain, radius)
    c = pk.centres
    assert pk.verify(domain)
    # The checks themselves, independently of verify().
    assert np.all(domain.clearance(c) >= radius - 1e-9)
    d = np.linalg.norm(c[:, None] - c[None], axis=-1) + np.eye(len(c)) * 1e9
    assert d.min() >= 2 * radius - 1e-9
    assert 1 <= pk.count <= B.packing_number(domain.volume, radius)


def test_cube5_holds_fourteen():
    # [0,5]^3, r = 1: centres in [1,4]^3; the FCC cell of side 2 sqrt 2 < 3 fits (corners + face centres).
    assert best_packing(cube(5.0), 1.0).count >= 14


def test_verify_rejects_overlap_and_outside():
    d = cube(5.0)
    assert not verify_packing(d, np.array([[1.0, 1, 1], [2.5, 1, 1]]), 1.0)   # 1.5 m apart < 2 m
    assert not verify_packing(d, np.array([[0.5, 2.5, 2.5]]), 1.0)            # ball leaves the cube
    assert verify_packing(d, np.array([[1.0, 1, 1], [3.0, 1, 1]]), 1.0)


def test_greedy_fills_an_empty_domain():
    d = cube(6.0)
    filled = greedy_fill(d, 1.0, np.zeros((0, 3)))
    assert verify_packing(d, filled, 1.0) and len(filled) >= 8


def test_lattice_packing_is_deterministic():
    a = lattice_packing(cube(7.0), 1.0)
    b = lattice_packing(cube(7.0), 1.0)
    assert a.method == b.method and np.array_equal(a.centres, b.centres)
