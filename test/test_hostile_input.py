"""Hostile input gets one clear line, within seconds and bounded memory; file-system faults never cost a run's result.

Through the installed executables (``simulate`` above all): every bad input is answered by exit
2 and exactly one stderr line within 5 s; a run whose output files cannot be written (full disk,
read-only or vanished folder) prints its summary, leaves nothing half-written and exits 3. A
seeded fuzz loop mutates the shipped scenarios and requires a valid ``Scenario`` or a
``ConfigError`` from each, fast and small. The full-disk and read-only cases mount a small tmpfs
and need root (skipped otherwise, with the reason).
"""

import json
import os
import random
import re
import resource
import shutil
import subprocess
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from ament_index_python.packages import get_package_prefix

from conftest import CONFIG
from rostest_util import isolated_env
from drone_density_ros.cli.common import OUTPUT_FAULT, write_outputs
from drone_density_ros.core.config_checks import ConfigError, expect_int, expect_number, expect_str, shown
from drone_density_ros.core.limits import MAX_DRONES, MAX_HORIZON, MAX_STEPS
from drone_density_ros.core.scenario import Scenario, load_scenario
from drone_density_ros.core.yaml_safe import SCENARIO_LIMITS, parse_yaml
from drone_density_ros.io.bag_metadata import write_metadata_file

BIN = Path(get_package_prefix('drone_density_ros')) / 'lib' / 'drone_density_ros'
DEFAULT = CONFIG / 'default.yaml'
HEAD = 'domain: {type: cube, side: 5.0}\nv_max: 2.5\nu_max: 3.0\n'
"""A scenario without its drones."""
BASE = HEAD + 'drones: {count: 2, radius: 1.0}\n'
"""A small valid scenario (two drones)."""


def run_exe(name, *args, timeout=60, **kwargs):
    """Run an installed executable; returns the completed process and its wall time [s]."""
    t0 = time.monotonic()
    res = subprocess.run([str(BIN / name), *map(str, args)], capture_output=True, text=True, timeout=timeout, **kwargs)
    return res, time.monotonic() - t0


def the_line(res) -> str:
    """The one stderr line of a refused input (asserts there is exactly one, and no traceback)."""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in res.stderr, res.stderr[-3000:]
    return lines[0]


def bomb(levels: int, use: str = 'name') -> str:
    """A "billion laughs": anchors a0..a{levels-1}, each nine aliases of the one before (9^levels strings
    expanded), the last used as ``use`` in an otherwise valid scenario."""
    out = ['x0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    out += [f'x{k}: &a{k} [' + ', '.join([f'*a{k - 1}'] * 9) + ']' for k in range(1, levels)]
    return '\n'.join(out) + f'\n{use}: *a{levels - 1}\n' + BASE


def small_bomb(levels: int = 4, field: str = 'name') -> str:
    """Nested aliases inside a checked field, within the loader's limits (9^levels strings when expanded)."""
    anchors = ['&a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    anchors += [f'&a{k} [' + ', '.join([f'*a{k - 1}'] * 9) + ']' for k in range(1, levels)]
    return f'{field}: [' + ', '.join(anchors) + ']\n' + BASE


def listed(n: int) -> str:
    return HEAD + 'drones:\n' + ''.join(f'  - {{radius: 0.01, start: [{0.1 + i * 0.02:.2f}, 1, 1], goal: [1, 1, 1]}}\n'
                                        for i in range(n))


# name -> (file content, extra arguments, a regular expression the one stderr line must match)
BAD_FILES = {
    'alias bomb (billion laughs)': (bomb(9), [], r'more than 100000 nodes with the aliases expanded'),
    'alias bomb in a checked field': (small_bomb(4, 'name'), [], r"name: must be a string, got list \[\['lol', .*\.\.\.$"),
    'alias bomb in a numeric field': (small_bomb(4, 'description').replace('description', 'v_max', 1).replace(
        'v_max: 2.5\n', ''), [], r"v_max: must be a number, got list \[\['lol'"),
    'count 1000000000': (HEAD + 'drones: {count: 1000000000, radius: 1.0}\n', [],
                         rf'drones\.count: 1000000000 drones: at most {MAX_DRONES} .*packing bound of Theorem 1 allows N <= 22'),
    'count 100000000': (HEAD + 'drones: {count: 100000000, radius: 1.0}\n', [], r'drones\.count: 100000000 drones: at most'),
    'count above the packing bound': (HEAD + 'drones: {count: 23, radius: 1.0}\n', [], r'exceed the packing bound'),
    'too many listed drones': (listed(MAX_DRONES + 1), [], rf'drones: {MAX_DRONES + 1} drones: at most {MAX_DRONES}'),
    'too many radii': (HEAD + 'drones: {count: 2, radii: [' + ', '.join(['0.1'] * (MAX_DRONES + 1)) + ']}\n', [],
                       rf'drones\.radii: {MAX_DRONES + 1} radii: at most {MAX_DRONES}'),
    'random bytes': (None, [], r'not UTF-8 text: byte 0x[0-9a-f]{2} at byte offset \d+'),
    'horizon 200 in the file': (BASE + 'mpc: {horizon: 200}\n', [], rf'mpc\.horizon: must be <= {MAX_HORIZON}, got 200 \('),
    'duplicate key': (BASE + 'v_max: 250\n', [], r"duplicate key 'v_max' \(first on line 2.*\(line 5, column 1\)"),
    'duplicate key in a nested mapping': (BASE + 'mpc: {horizon: 5, horizon: 6}\n', [], r"duplicate key 'horizon'"),
    'nesting too deep': (BASE.replace('v_max: 2.5', 'v_max: ' + '[' * 200 + ']' * 200), [], r'nested deeper than 32'),
    'too many nodes': (BASE + 'description: [' + ', '.join(['1'] * 30000) + ']\n', [], r'more than 20000 nodes'),
    'too many aliases': ('a: &a 1\n' + BASE + 'description: [' + ', '.join(['*a'] * 1500) + ']\n', [],
                         r'more than 1000 aliases'),
    'recursive alias': (BASE + 'description: &r [*r]\n', [], r'recursive aliases are refused'),
    'file too large': ('#' * (SCENARIO_LIMITS.max_bytes + 10) + '\n' + BASE, [], r'larger than 1048576 bytes'),
    'integer of 5000 digits': (BASE.replace('2.5', '9' * 5000, 1), [], r'an integer of more than 4300 digits'),
    'integer of 400 digits': (BASE.replace('2.5', '9' * 400, 1), [], r'v_max: must be finite, got an integer of about 40[01] '),
    'control character': (BASE + 'name: "a\x01b"\n', [], r'unacceptable character #x0001'),
    'python object tag': (BASE + 'name: !!python/object/apply:os.system ["true"]\n', [], r'could not determine a constructor'),
    'run of too many steps': (BASE + 'run: {time_limit_s: 20000}\n', [], rf'200000 steps: at most {MAX_STEPS}'),
    'run of too many drone-steps': (HEAD.replace('5.0', '50.0') + 'drones: {count: 100, radius: 1.0}\n'
                                    'run: {time_limit_s: 3000}\n', [], r'3000000 drone-steps: at most 2000000'),
    'tiny dt': (BASE + 'dt: 1.0e-300\n', [], r'u_max: a stop from v_max = 2\.5 m/s .* control periods of dt = 1e-300 s: '
                                               r'at most 1000'),
    'slow braking': (BASE.replace('u_max: 3.0', 'u_max: 0.001'), [], r'takes 25000 control periods'),
    'huge speed': (BASE.replace('v_max: 2.5', 'v_max: 1.0e+300'), [], r'v_max: must be <= 1e\+06, got 1e\+300'),
    'huge domain': (BASE.replace('side: 5.0', 'side: 1.0e+308'), [], r'domain: reaches 1e\+308 m from the origin: at most'),
    'tiny domain': (BASE.replace('side: 5.0', 'side: 1.0e-300'), [], r'domain: is 1e-300 m across: at least 1e-06 m'),
    'huge radius': (BASE.replace('radius: 1.0', 'radius: 1.0e+300'), [], r'drones\.radius: must be within 1e\+06 m'),
    'huge weight': (BASE + 'mpc: {q_terminal: 1.0e+300}\n', [], r'mpc\.q_terminal: must be <= 1e\+06'),
    'a huge value in a message': (BASE.replace('2.5', '"' + 'x' * 100000 + '"', 1), [],
                                  r"v_max: must be a number, got str 'x+\.\.\.x*'$"),
    'numbers shown plainly': (HEAD + 'drones: [{radius: 1, start: [7, 1, 1], goal: [2, 2, 2]}]\n', [],
                              r'at \[7\.0, 1\.0, 1\.0\] leaves the domain'),
    'horizon override': (None, ['--horizon', 100000], rf'--horizon \(mpc\.horizon\): must be <= {MAX_HORIZON}, got 100000'),
    'seed override': (None, ['--seed', -1], r'--seed \(mpc\.seed\): must be >= 0, got -1'),
    'time-limit override': (None, ['--time-limit', 1e7], r'--time-limit \(run\.time_limit_s\): must be <= 1e\+06'),
    'time-limit override of too many steps': (None, ['--time-limit', 20000],
                                              r'--time-limit \(run\.time_limit_s\): .*200000 steps: at most'),
    'solver override': (None, ['--solver', 'no.such:Thing'], r'--solver \(mpc\.solver\): .*does not import'),
    'a malformed option': (None, ['--horizon', 'abc'], r"arguments: argument --horizon: invalid int value: 'abc'"),
}


@pytest.mark.parametrize('case', list(BAD_FILES))
def test_bad_input_is_one_line_exit_2_within_seconds(case, tmp_path):
    text, extra, pattern = BAD_FILES[case]
    path = DEFAULT
    if case == 'random bytes':
        path = tmp_path / 'random.yaml'
        path.write_bytes(bytes(random.Random(0).randrange(256) for _ in range(3000)))
    elif text is not None:
        path = tmp_path / 'bad.yaml'
        path.write_text(text)
    res, wall = run_exe('simulate', path, *extra, '--out', tmp_path / 'out', timeout=30)
    assert res.returncode == 2, res.stdout[-2000:] + res.stderr[-2000:]
    line = the_line(res)
    assert re.search(pattern, line), line
    assert wall < 5.0, f'{case}: {wall:.1f} s'
    assert len(line) < 600 and 'np.' not in line, line
    assert not (tmp_path / 'out').exists()                       # refused before the run
    assert resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss < 1 << 20   # KiB: no child above 1 GiB


def test_box_domain_message_shows_plain_numbers():
    from drone_density_ros.core.scenario import scenario_from_dict

    with pytest.raises(ConfigError) as err:
        scenario_from_dict({'domain': {'type': 'box', 'lower': [0, 0, 7], 'upper': [5, 5, 5]}, 'v_max': 2.5,
                            'u_max': 3.0, 'drones': {'count': 1, 'radius': 1.0}})
    assert 'np.' not in str(err.value) and '[5.0, 5.0, 5.0]' in str(err.value)


def test_shown_values_are_plain_and_bounded_in_bounded_time():
    nested = ['lol'] * 9
    for _ in range(8):
        nested = [nested] * 9                                    # 9^9 strings if expanded
    t0 = time.monotonic()
    assert shown(np.float64(7.0)) == '7.0' and shown([np.float64(1.5), np.int64(3)]) == '[1.5, 3]'
    assert shown(np.arange(1e6)).startswith('[0.0, 1.0,') and len(shown(np.arange(1e6))) <= 80
    assert len(shown(nested)) <= 80 and len(shown('x' * 10**6)) <= 80
    assert shown(10**40) == '1e+40' and shown(-10**5000) == 'a negative integer of about 5001 digits'
    assert time.monotonic() - t0 < 0.5
    for check in (lambda: expect_number(nested, 'f'), lambda: expect_str(nested, 'f'),
                  lambda: expect_int(10**5000, 'f', maximum=5), lambda: expect_int(np.int64(7), 'f', maximum=5),
                  lambda: expect_number(np.float64(7.5), 'f', maximum=5)):
        with pytest.raises(ConfigError) as err:
            check()
        assert len(str(err.value)) < 200 and 'np.' not in str(err.value), str(err.value)


def test_loader_keeps_merge_keys_and_anchors_that_are_fine():
    data = parse_yaml(b'base: &b {x: 1, y: 2}\nother:\n  <<: *b\n  y: 3\nlist: [*b, *b]\n', 't')
    assert data['other'] == {'x': 1, 'y': 3} and data['list'] == [{'x': 1, 'y': 2}] * 2


def test_swarm_bench_and_experiment_options_are_checked_before_anything_runs(tmp_path):
    for exe, args, pattern in (
            ('swarm', [DEFAULT, '--rate', 0], r'--rate: must be >= 0\.001, got 0'),
            ('swarm', [DEFAULT, '--odom-rate', 1e9], r'--odom-rate: must be <= 10000'),
            ('swarm', [DEFAULT, '--time-limit', 1e9], r'--time-limit \(run\.time_limit_s\): must be <= 1e\+06'),
            ('swarm', [DEFAULT, '--solver', 'bogus'], r"--solver \(mpc\.solver\): unknown back-end 'bogus'"),
            ('swarm', [DEFAULT, '--monitor-timeout', -1], r'--monitor-timeout: must be non-negative, got -1'),
            ('bench', ['--solver', 'bogus'], r"--solver: unknown back-end 'bogus'"),
            ('bench', ['--only', 0], r'--only: must be >= 1, got 0'),
            ('experiment', ['tables', '--seeds', 10**9], r'--seeds: must be <= 100, got 1000000000'),
            ('experiment', ['horizon-sweep', '--workers', 10**5], r'--workers: must be <= \d+, got 100000'),
            ('experiment', ['validation', '--n-max', 10**6], rf'--n-max: must be <= {MAX_DRONES}, got 1000000')):
        out = tmp_path / f'out_{exe}'
        res, wall = run_exe(exe, *args, *(['--out', out] if exe != 'bench' else []), timeout=30)
        assert res.returncode == 2, (exe, args, res.stdout[-1000:], res.stderr[-2000:])
        assert re.search(pattern, the_line(res)), (exe, args, res.stderr)
        assert wall < 10.0 and not out.exists(), (exe, args, wall)


def test_bounds_refuses_extreme_numbers_and_skips_a_huge_finite_packing():
    for args, pattern in ((['--side', 1e308], r'--side: must be <= 1e\+06, got 1e\+308'),
                          (['--radius', 1e-300], r'--radius: must be >= 1e-06, got 1e-300')):
        res, wall = run_exe('bounds', *args, timeout=30)
        assert res.returncode == 2 and re.search(pattern, the_line(res)) and wall < 5.0, res.stderr
    res, wall = run_exe('bounds', '--radius', 0.05, '--json', timeout=60)     # N_pack 176777: 13 GiB at 1414 before
    assert res.returncode == 0 and wall < 10.0, res.stderr[-2000:]
    report = json.loads(res.stdout)
    assert report['packing_finite_lower_bound'] is None and any('skipped' in n for n in report['notes'])


def test_node_parameter_ranges_are_the_core_limits():
    from drone_density_ros.nodes.swarm_config import SWARM_PARAMS

    ranges = {p.name: p.maximum for p in SWARM_PARAMS}
    assert ranges['horizon'] == MAX_HORIZON and ranges['num_drones'] == MAX_DRONES


# -- file-system faults -------------------------------------------------------------------------


@pytest.fixture
def small_disk(tmp_path):
    """A 400 KiB tmpfs (root only), unmounted afterwards."""
    disk = tmp_path / 'disk'
    disk.mkdir()
    if os.geteuid() != 0 or shutil.which('mount') is None:
        pytest.skip('needs root and mount(8) to mount a small tmpfs (a full and a read-only file system)')
    res = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=400k', 'tmpfs', str(disk)], capture_output=True, text=True)
    if res.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {res.stderr.strip()}')
    try:
        yield disk
    finally:
        subprocess.run(['umount', '-l', str(disk)], capture_output=True)


def fill(disk: Path, leave: int = 0) -> None:
    """Fill ``disk`` up to ``leave`` bytes."""
    free = shutil.disk_usage(disk).free
    with open(disk / 'filler', 'wb') as fp:
        try:
            fp.write(b'\0' * max(0, free - leave))
        except OSError:
            pass


def leftovers(folder: Path) -> list[str]:
    """Temporary files left anywhere below ``folder`` (hidden names: the atomic writers' temporaries)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob('.*'))


def test_simulate_on_a_full_disk_prints_the_summary_and_exits_3(small_disk):
    fill(small_disk)
    res, _ = run_exe('simulate', DEFAULT, '--time-limit', 3, '--out', small_disk / 'run', '--json')
    assert res.returncode == OUTPUT_FAULT, res.stderr[-2000:]
    line = the_line(res)
    assert 'No space left on device' in line and 'trajectory.npz' in line and 'the summary is on stdout' in line, line
    assert json.loads(res.stdout)['steps'] == 30                 # the result reached stdout
    assert leftovers(small_disk / 'run') == []
    for f in (small_disk / 'run').iterdir():                     # what was written is complete
        assert f.name == 'summary.json' and json.loads(f.read_text())['steps'] == 30


def test_simulate_into_a_read_only_folder_prints_the_summary_and_exits_3(small_disk):
    (small_disk / 'run').mkdir()
    subprocess.run(['mount', '-o', 'remount,ro', str(small_disk)], check=True)
    res, _ = run_exe('simulate', DEFAULT, '--time-limit', 2, '--out', small_disk / 'run')
    assert res.returncode == OUTPUT_FAULT, res.stderr[-2000:]
    line = the_line(res)
    assert 'summary.json, trajectory.npz could not be written' in line and 'Read-only file system' in line, line
    assert 'outcome     time_limit after 20 steps' in res.stdout
    assert list((small_disk / 'run').iterdir()) == []


def _progress_run(out: Path, *extra):
    """``simulate`` with progress lines; returns the process once it is running (its first progress line is in)."""
    proc = subprocess.Popen([str(BIN / 'simulate'), str(DEFAULT), '--time-limit', '10', '--progress', '--out', str(out),
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stderr.readline()
    assert first.strip().startswith('t ='), first
    return proc


def test_simulate_whose_folder_vanishes_during_the_run_recreates_it(tmp_path):
    out = tmp_path / 'gone' / 'run'
    proc = _progress_run(out)
    shutil.rmtree(tmp_path / 'gone')                             # the folder (and its parent) vanish mid-run
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    assert json.loads((out / 'summary.json').read_text())['steps'] == 100 and (out / 'trajectory.npz').is_file()


def test_simulate_whose_folder_is_replaced_by_a_file_keeps_the_summary(tmp_path):
    out = tmp_path / 'run'
    proc = _progress_run(out, '--json')
    shutil.rmtree(out)
    out.write_text('not a folder')
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == OUTPUT_FAULT, stderr
    errors = [line for line in stderr.splitlines() if not line.strip().startswith('t =')]
    assert len(errors) == 1 and 'could not be written' in errors[0] and 'File exists' in errors[0], stderr
    assert json.loads(stdout)['steps'] == 100 and out.read_text() == 'not a folder'


def test_write_outputs_reports_what_is_lost_and_leaves_no_temporary(tmp_path):
    def no_space(path):
        Path(path).write_bytes(b'half')
        raise OSError(28, 'No space left on device')

    lost = write_outputs(tmp_path, {'summary.json': '{}\n', 'big.npz': no_space, 'last.txt': 'x'})
    assert lost.startswith('the run finished but big.npz could not be written') and 'errno 28 ENOSPC' in lost
    assert sorted(p.name for p in tmp_path.iterdir()) == ['last.txt', 'summary.json']
    assert write_outputs(tmp_path / 'new' / 'folder', {'a.txt': 'a'}) is None


def test_bag_metadata_on_a_full_disk_leaves_no_temporary(small_disk):
    (small_disk / 'bag').mkdir()
    fill(small_disk)
    with pytest.raises(OSError):
        write_metadata_file(small_disk / 'bag', {'version': 9, 'topics': ['x' * 1000] * 100})
    assert list((small_disk / 'bag').iterdir()) == []


def test_bench_json_into_a_read_only_folder_exits_3(small_disk):
    subprocess.run(['mount', '-o', 'remount,ro', str(small_disk)], check=True)
    res, _ = run_exe('bench', '--quick', '--only', 2, '--json', small_disk / 'bench.json', timeout=120)
    assert res.returncode == OUTPUT_FAULT, res.stderr[-2000:]
    assert 'bench.json could not be written' in the_line(res) and 'runs 1, separation violations' in res.stdout


def test_experiment_into_a_read_only_folder_is_one_line_and_exit_3(small_disk):
    (small_disk / 'exp').mkdir()
    subprocess.run(['mount', '-o', 'remount,ro', str(small_disk)], check=True)
    res, _ = run_exe('experiment', 'tables', '--quick', '--no-progress', '--out', small_disk / 'exp', timeout=300)
    assert res.returncode == OUTPUT_FAULT, res.stderr[-2000:]
    assert 'cannot write to' in the_line(res) and 'Read-only file system' in the_line(res)


def test_swarm_on_a_full_disk_keeps_the_summary_and_says_what_was_lost(small_disk):
    res, _ = run_exe('swarm', DEFAULT, '--out', small_disk / 'run', timeout=240, env=isolated_env())
    assert res.returncode == OUTPUT_FAULT, res.stdout[-2000:] + res.stderr[-3000:]
    line = the_line(res)
    assert 'No space left on device' in line and 'the bag is cut short or missing' in line, line
    assert 'outcome     reached' in res.stdout                    # the result reached stdout
    assert leftovers(small_disk / 'run') == []                  # no .metadata.yaml.tmp, no half summary


# -- fuzz -------------------------------------------------------------------------------------------

SHIPPED = sorted(p for p in CONFIG.glob('*.yaml') if p.name != 'paper_cube5_n8.yaml')   # (n8: 0.7 s to place)
NASTY_NUMBERS = ('1e400', '-1', '-0.0', '.nan', '.inf', '-.inf', '0', '1000000000', '9' * 30, '"12"', 'abc', '[]', '{}',
                 'null', 'true', '0x10', '1_000', '2001-12-14', '1e-300', '7.0e+5')


def mutate(text: str, rng: random.Random) -> tuple[str, bytes]:
    """One random mutation of a scenario's text: (what was done, the mutated bytes)."""
    lines = text.splitlines(keepends=True)
    data = text.encode()
    op = rng.choice(('flip', 'delete', 'duplicate', 'number', 'rename', 'alias', 'nest', 'truncate', 'insert', 'bomb'))
    i = rng.randrange(len(lines))
    if op == 'flip':
        k = rng.randrange(len(data))
        return op, data[:k] + bytes([rng.randrange(256)]) + data[k + 1:]
    if op == 'delete':
        del lines[i]
    elif op == 'duplicate':
        lines.insert(i, lines[i])
    elif op == 'number':
        nums = list(re.finditer(r'(?<![\w.])-?\d+(\.\d+)?(e[-+]?\d+)?', text))
        if nums:
            m = rng.choice(nums)
            return op, (text[:m.start()] + rng.choice(NASTY_NUMBERS) + text[m.end():]).encode()
    elif op == 'rename':
        keys = list(re.finditer(r'(\w+):', text))
        if keys:
            m = rng.choice(keys)
            new = rng.choice((m.group(1)[:-1], m.group(1) + 's', m.group(1).upper(), 'x' * rng.randrange(1, 300)))
            return op, (text[:m.start(1)] + new + text[m.end(1):]).encode()
    elif op == 'alias':
        values = list(re.finditer(r'(\w+): ([^\n]+)', text))
        if len(values) >= 2:
            first, second = sorted(rng.sample(values, 2), key=lambda m: m.start())
            use = rng.choice(('*v', '[*v, *v, *v]', '[' + ', '.join(['*v'] * rng.randrange(1, 2000)) + ']'))
            return op, (text[:first.start(2)] + '&v ' + text[first.start(2):second.start(2)] + use
                        + text[second.end(2):]).encode()
    elif op == 'bomb':
        return op, (bomb(rng.randrange(2, 9)) if rng.random() < 0.5 else small_bomb(rng.randrange(1, 5))).encode()
    elif op == 'nest':
        depth = rng.randrange(1, 80)
        m = re.search(r': ([^\n{\[]+)', lines[i])
        if m:
            lines[i] = lines[i][:m.start(1)] + '[' * depth + m.group(1) + ']' * depth + lines[i][m.end(1):]
    elif op == 'truncate':
        return op, data[:rng.randrange(len(data))]
    elif op == 'insert':
        lines.insert(i, rng.choice(('\t\n', 'key: [unclosed\n', '"\n', '- item\n', '? complex\n', '\x00\n', '\u00e9: 1\n',
                                    'mpc: {horizon: 13}\n', '&a x: *a\n', '<<: {v_max: 1}\n')))
    return op, ''.join(lines).encode()


def test_fuzz_mutated_shipped_scenarios_give_a_scenario_or_a_config_error(tmp_path):
    rng = random.Random(20261218)
    path = tmp_path / 'mutant.yaml'
    outcomes = {'valid': 0, 'refused': 0}
    slowest, t_all = (0.0, ''), time.monotonic()
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    for k in range(300):
        base = rng.choice(SHIPPED)
        op, data = mutate(base.read_text(), rng)
        path.write_bytes(data)
        what = f'mutation {k} ({op} of {base.name}): {data[:3000]!r}'
        tracemalloc.start()
        t0 = time.monotonic()
        try:
            sc = load_scenario(path)
            assert isinstance(sc, Scenario), what
            outcomes['valid'] += 1
        except ConfigError as exc:
            assert '\n' not in str(exc) and len(str(exc)) < 1000, (what, str(exc))
            outcomes['refused'] += 1
        except Exception as exc:                                  # noqa: BLE001 - the point of the test
            pytest.fail(f'{what}\nraised {type(exc).__name__}: {exc}')
        finally:
            dt = time.monotonic() - t0
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert dt < 4.0, f'{what}: {dt:.2f} s (with tracemalloc on)'
        assert peak < 64 << 20, f'{what}: {peak / 2**20:.0f} MiB'
        slowest = max(slowest, (dt, what[:80]))
    assert outcomes['valid'] > 20 and outcomes['refused'] > 100, outcomes
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 200 << 10       # KiB
    print(f'fuzz: {outcomes}, {time.monotonic() - t_all:.1f} s in all, slowest {slowest[0]:.2f} s: {slowest[1]}')


def test_fuzz_a_few_mutations_through_simulate(tmp_path):
    """The executable gives what the loader gives: a short run (exit 0), or exit 2 with the same one line."""
    rng = random.Random(7)
    picked = {'valid': 0, 'refused': 0}
    k = 0
    while min(picked.values()) < 3 and k < 200:
        k += 1
        base = rng.choice(SHIPPED)
        op, data = mutate(base.read_text(), rng)
        path = tmp_path / f'mutant{k}.yaml'
        path.write_bytes(data)
        try:
            sc = load_scenario(path)
            kind, expected, limit = 'valid', None, ['--time-limit', f'{3 * sc.dt:.6g}']
        except ConfigError as exc:
            kind, expected, limit = 'refused', f'error: {exc}', []
        if picked[kind] >= 3:
            continue
        picked[kind] += 1
        res, wall = run_exe('simulate', path, *limit, timeout=60)
        what = f'mutation {k} ({op} of {base.name}): {data[:2000]!r}'
        if kind == 'valid':
            assert res.returncode == 0 and 'outcome' in res.stdout, (what, res.stderr[-2000:])
        else:
            assert res.returncode == 2 and the_line(res) == expected, (what, res.stderr[-2000:])
        assert wall < 30.0, (what, wall)
    assert min(picked.values()) == 3, picked
