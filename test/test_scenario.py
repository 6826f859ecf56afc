"""Scenario loading: the shipped configs, the generators, and one test per kind of bad input."""

import copy

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from drone_density_ros.core.scenario import (GENERATORS, Scenario, generate_drones, load_scenario,
                                             scenario_from_dict, validate_drones)
from drone_density_ros.core.domain import Sphere, cube
from drone_density_ros.core.config_checks import ConfigError

BASE = {
    'name': 't', 'domain': {'type': 'cube', 'side': 5.0}, 'v_max': 2.5, 'u_max': 3.0, 'dt': 0.1,
    'drones': [{'radius': 1.0, 'start': [1.01, 1.01, 1.01], 'goal': [3.99, 3.99, 3.99]},
               {'radius': 1.0, 'start': [3.99, 3.99, 3.99], 'goal': [1.01, 1.01, 1.01]}],
}


def with_(path, value):
    d = copy.deepcopy(BASE)
    node = d
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return d


def test_every_shipped_config_loads():
    files = sorted(CONFIG.glob('*.yaml'))
    assert len(files) >= 15
    for f in files:
        sc = load_scenario(f)
        assert isinstance(sc, Scenario) and sc.n >= 1
        validate_drones(sc.domain, sc.drones)


def test_the_yaml_form_of_every_scenario_is_plain_yaml_and_reloads_as_the_same_scenario(tmp_path):
    # `swarm FILE --time-limit T` writes this form for its nodes; a file listing its drones once gave numpy floats
    # here and the command died in yaml.safe_dump (found 2026-12-24)
    listed = tmp_path / 'listed.yaml'
    listed.write_text(yaml.safe_dump(load_scenario(CONFIG / 'default.yaml').to_dict()))
    for f in [listed, *sorted(CONFIG.glob('*.yaml'))]:
        sc = load_scenario(f)
        again = tmp_path / 'again.yaml'
        again.write_text(yaml.safe_dump(sc.to_dict(), sort_keys=False))
        back = load_scenario(again)
        assert np.array_equal(back.starts, sc.starts) and np.array_equal(back.goals, sc.goals), f
        assert np.array_equal(back.radii, sc.radii) and back.mpc == sc.mpc and back.run == sc.run, f


def test_default_is_the_papers_example():
    sc = load_scenario(CONFIG / 'default.yaml')
    assert sc.domain == cube(5.0) and sc.n == 6 and sc.mpc.horizon == 5
    assert np.all(sc.radii == 1.0) and (sc.v_max, sc.u_max, sc.dt) == (2.5, 3.0, 0.1)
    assert np.allclose(sc.goals, 5.0 - sc.starts)          # antipodal through the centre (2.5, 2.5, 2.5)
    assert (sc.mpc.q_position, sc.mpc.q_velocity, sc.mpc.r_input) == (6.0, 1.0, 1.0)


def test_paper_series_and_validation_configs_are_shipped():
    for n in range(2, 9):
        assert load_scenario(CONFIG / f'paper_cube5_n{n}.yaml').n == n
    sph = load_scenario(CONFIG / 'paper_sphere_n6.yaml')
    assert isinstance(sph.domain, Sphere) and sph.domain.radius == 3.1
    assert len(list(CONFIG.glob('validation_cube8_*.yaml'))) == 5
    assert len(list(CONFIG.glob('validation_cube9_*.yaml'))) >= 6


def test_round_trip_through_dict():
    sc = load_scenario(CONFIG / 'default.yaml')
    again = scenario_from_dict(yaml.safe_load(yaml.safe_dump(sc.to_dict())))
    assert again == sc


@pytest.mark.parametrize('kind', GENERATORS)
@pytest.mark.parametrize('seed', range(6))
def test_generators_give_valid_deterministic_scenarios(kind, seed):
    for domain, n in ((cube(5.0), 4), (cube(8.0), 10), (Sphere((0, 0, 0), 3.1), 3)):
        radii = np.ones(n)
        if kind == 'crossing' and n > 6:
            continue
        s1, g1 = generate_drones(kind, domain, radii, seed)
        s2, g2 = generate_drones(kind, domain, radii, seed)
        assert np.array_equal(s1, s2) and np.array_equal(g1, g2)
        from drone_density_ros.core.scenario import DroneSpec
        validate_drones(domain, tuple(DroneSpec(1.0, tuple(s), tuple(g)) for s, g in zip(s1, g1)))
        if kind in ('antipodal', 'opposite_faces', 'crossing'):
            assert np.allclose(g1, 2 * domain.center - s1)


def test_dense_antipodal_falls_back_to_a_lattice():
    s, g = generate_drones('antipodal', cube(5.0), np.ones(8), 0)
    assert len(s) == 8


@pytest.mark.parametrize('seed', range(4))
def test_tight_antipodal_swap_is_found(seed):
    # r = 1.5 m in [0,5]^3: admissible centres [1.5,3.5]^3, so two drones fit only near opposite corners
    from drone_density_ros.core.scenario import DroneSpec
    s, g = generate_drones('antipodal', cube(5.0), np.full(2, 1.5), seed)
    validate_drones(cube(5.0), tuple(DroneSpec(1.5, tuple(a), tuple(b)) for a, b in zip(s, g)))
    assert np.linalg.norm(s[0] - s[1]) >= 3.0 and np.allclose(g, 2 * 2.5 - s)
    with pytest.raises(ConfigError, match='drones.count'):
        generate_drones('antipodal', cube(5.0), np.full(3, 1.5), seed)


# ---- bad input: one test per kind, each checking the message names the field and the problem.

def err(data):
    with pytest.raises(ConfigError) as info:
        scenario_from_dict(data)
    return str(info.value)


def test_unknown_top_level_key():
    assert 'vmax: unknown key' in err(with_(['vmax'], 2.0)) and "did you mean 'v_max'" in err(with_(['vmax'], 2.0))


def test_unknown_nested_keys():
    assert 'mpc.horizn: unknown key' in err(with_(['mpc'], {'horizn': 5}))
    assert 'run.timeout: unknown key' in err(with_(['run'], {'timeout': 5}))
    assert 'drones[0].velocity: unknown key' in err(with_(['drones', 0, 'velocity'], [0, 0, 0]))


def test_wrong_types():
    assert 'v_max: must be a number' in err(with_(['v_max'], 'fast'))
    assert 'mpc.horizon: must be an integer' in err(with_(['mpc'], {'horizon': 2.5}))
    assert 'drones[1].start: must be a list of 3 numbers' in err(with_(['drones', 1, 'start'], 'origin'))
    assert "mpc.solver: unknown back-end 'magic': one of 'fast', 'exact'" in err(with_(['mpc'], {'solver': 'magic'}))
    assert 'drones: must be a mapping' in err(with_(['drones'], 'six'))


@pytest.mark.parametrize('path,value,msg', [
    (['drones', 0, 'radius'], 0.0, 'drones[0].radius: must be positive'),
    (['drones', 1, 'radius'], -1.0, 'drones[1].radius: must be positive'),
    (['v_max'], 0.0, 'v_max: must be positive'),
    (['u_max'], -3.0, 'u_max: must be positive'),
    (['dt'], 0.0, 'dt: must be positive'),
    (['v_max'], float('nan'), 'v_max: must be finite'),
    (['mpc'], {'horizon': 0}, 'mpc.horizon: must be >= 1'),
])
def test_non_positive_values(path, value, msg):
    assert msg in err(with_(path, value))


def test_missing_required_fields():
    d = copy.deepcopy(BASE)
    del d['u_max']
    assert 'u_max: required field is missing' in err(d)
    assert 'drones[0].goal: required field is missing' in err(with_(['drones', 0], {'radius': 1.0, 'start': [1, 1, 1]}))


def test_start_ball_leaving_the_domain():
    msg = err(with_(['drones', 0, 'start'], [0.5, 2.5, 2.5]))
    assert 'drones[0].start' in msg and 'leaves the domain' in msg and 'clearance 0.500 m' in msg


def test_goal_ball_leaving_the_domain():
    msg = err(with_(['drones', 1, 'goal'], [2.5, 2.5, 4.5]))
    assert 'drones[1].goal' in msg and 'leaves the domain' in msg


def test_two_starts_too_close():
    msg = err(with_(['drones', 1, 'start'], [2.0, 1.5, 1.0]))
    assert 'drones[0].start' in msg and 'drones 0 and 1' in msg and 'closer than r_0 + r_1 = 2 m' in msg


def test_two_goals_too_close():
    msg = err(with_(['drones', 1, 'goal'], [3.0, 3.5, 4.0]))
    assert 'goals of drones 0 and 1' in msg


def test_more_drones_than_the_packing_bound():
    msg = err(with_(['drones'], {'count': 30, 'radius': 1.0, 'generator': 'random'}))
    assert 'drones.count' in msg and 'packing bound' in msg and 'N <= 22' in msg


def test_unplaceable_count_is_refused_with_the_field():
    msg = err(with_(['drones'], {'count': 20, 'radius': 1.0, 'generator': 'antipodal'}))
    assert 'drones.count: could not place 20 drones' in msg


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match='cannot read scenario file'):
        load_scenario(tmp_path / 'missing.yaml')
    (tmp_path / 'bad.yaml').write_text('domain: [unclosed\n')
    with pytest.raises(ConfigError, match='not valid YAML'):
        load_scenario(tmp_path / 'bad.yaml')
    (tmp_path / 'empty.yaml').write_text('')
    with pytest.raises(ConfigError, match='empty'):
        load_scenario(tmp_path / 'empty.yaml')
    (tmp_path / 'field.yaml').write_text(yaml.safe_dump(with_(['v_max'], -1.0)))
    with pytest.raises(ConfigError, match=r'field.yaml: v_max: must be positive'):
        load_scenario(tmp_path / 'field.yaml')


def test_replace_keeps_validation_types():
    sc = scenario_from_dict(BASE)
    sc2 = sc.replace(mpc={'horizon': 8}, run={'time_limit_s': 5.0})
    assert sc2.mpc.horizon == 8 and sc2.run.time_limit_s == 5.0 and sc.mpc.horizon == 5
