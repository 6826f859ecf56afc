"""The `bounds` executable reproduces the paper's printed numbers."""

import json
import subprocess
import sys

from conftest import CONFIG, ROOT
from test_bounds import TABLE1, TABLE2


def run(*args):
    out = subprocess.run([sys.executable, '-m', 'drone_density_ros.cli.bounds', *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    return out


def test_table_text_has_every_row_of_tables_1_and_2():
    out = run('--table')
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    t1 = lines[:lines.index('')]
    t2 = lines[lines.index('') + 1:]
    for (u, v), (rho, n) in TABLE1.items():
        assert any(line.split()[:4] == [f'{u:.1f},', f'{v:.1f}', rho, n] for line in t1), (u, v)
    for (u, v), cols in TABLE2.items():
        want = [f'{u:.1f},', f'{v:.1f}'] + [x for c in cols for x in c]
        assert any(line.split() == want for line in t2), (u, v)
    assert 'N = 90 for r_s = 1 m' in out.stdout
    assert 'N = 128 for r_s = 1 m, N = 38 for r_s = 1.5 m, N = 16 for r_s = 2 m' in out.stdout
    assert 'Section 5.1: N <= 22' in out.stdout
    assert 'rho_dyn = 4.08 m, rho_dyn_jam = 1.52 m, N_dyn_jam = 6.28' in out.stdout


def test_json_report_for_the_default_scenario():
    out = run('--scenario', str(CONFIG / 'default.yaml'), '--json')
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert rep['packing_number_floor'] == 22 and rep['n_drones'] == 6
    assert round(rep['rho_dyn_m'], 2) == 4.08 and round(rep['dynamic_jamming_number'], 2) == 6.28
    assert rep['packing_finite_lower_bound'] >= 14


def test_table_json():
    out = run('--table', '--json')
    tables = json.loads(out.stdout)
    assert [t['static_packing_limit'] for t in tables] == [[90], [128, 38, 16]]


def test_custom_domain_and_bad_input():
    out = run('--side', '8', '--v-max', '2.5', '--u-max', '3', '--no-finite')
    assert out.returncode == 0 and 'dynamic jam (Tables 1-2) delta3|Omega|/V(B_rho_dyn_jam) = 25.73' in out.stdout
    bad = run('--radius', '-1')
    assert bad.returncode == 2 and 'error: --radius: must be positive' in bad.stderr and 'Traceback' not in bad.stderr
    missing = run('--scenario', 'nope.yaml')
    assert missing.returncode == 2 and 'cannot read scenario file' in missing.stderr
