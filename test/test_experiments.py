"""The `experiment` executable: real quick sweeps (no mocks), resume from the cache, Dask, bad input.

The quick sweeps run once per module (fixtures) and several tests read their report folders.
Budget: about a minute and a half on 2 cores.
"""

import json
import re
import socket
import subprocess
import sys

import pytest

from conftest import ROOT
from drone_density_ros.experiments.aggregate import simulated
from drone_density_ros.experiments.progress import Progress
from drone_density_ros.experiments.report import load_runs
from drone_density_ros.experiments.spec import RunSpec, run_key, scenario_spec, spread_subset
from drone_density_ros.experiments.validation import level_verdict

REPORT = ('runs.csv', 'summary.md', 'findings.md')


def experiment(*args, timeout=300):
    return subprocess.run([sys.executable, '-m', 'drone_density_ros.cli.experiment', *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def snapshot(folder):
    return {name: (folder / name).read_bytes() for name in REPORT}


def session(folder):
    return json.loads((folder / 'session.json').read_text())


def same_core(first, second):
    """Skip when core/*.py changed between two invocations (the cache is then rightly invalidated)."""
    if first['code_version'] != second['code_version']:
        pytest.skip('drone_density_ros/core changed between the two invocations (new code version, new keys)')


def line(findings, prefix):
    hits = [x for x in findings.splitlines() if x.startswith(prefix)]
    assert len(hits) == 1, (prefix, findings)
    return hits[0]


def outcome_line(rows):
    counts = {k: 0 for k in ('reached', 'unreachable', 'deadlock', 'infeasible', 'time_limit', 'not_placeable', 'error')}
    for r in rows:
        counts[r['outcome']] += 1
    return (f'- Outcomes: {len(rows)} runs: reached {counts["reached"]}, unreachable {counts["unreachable"]}, '
            f'deadlock {counts["deadlock"]}, infeasible '
            f'{counts["infeasible"]}, time_limit {counts["time_limit"]}, not placeable {counts["not_placeable"]}, '
            f'error {counts["error"]}.')


def largest_resolved(rows, rule):
    """The largest N whose placeable runs satisfy ``rule(reached, placeable)`` (0 when none), from the rows alone."""
    best = 0
    for n in sorted({r['n_drones'] for r in rows}):
        placed = [r for r in rows if r['n_drones'] == n and r['outcome'] != 'not_placeable']
        if placed and rule(sum(r['outcome'] == 'reached' for r in placed), len(placed)):
            best = n
    return best


def quick_report(tmp_path_factory, name):
    """Run ``experiment NAME --quick`` once; (folder, process result, file snapshot, session.json)."""
    out = tmp_path_factory.mktemp('exp') / name
    res = experiment(name, '--quick', '--workers', '2', '--out', str(out))
    assert res.returncode == 0, res.stderr
    return out, res, snapshot(out), session(out)


@pytest.fixture(scope='module')
def sweep(tmp_path_factory):
    return quick_report(tmp_path_factory, 'horizon-sweep')


@pytest.fixture(scope='module')
def validation(tmp_path_factory):
    return quick_report(tmp_path_factory, 'validation')


@pytest.fixture(scope='module')
def capacity(tmp_path_factory):
    return quick_report(tmp_path_factory, 'capacity')


@pytest.fixture(scope='module')
def margins(tmp_path_factory):
    return quick_report(tmp_path_factory, 'margins')


# --- small pieces -------------------------------------------------------------------------------


def test_keys_are_stable_and_distinguish_runs():
    sc = scenario_spec('a', {'type': 'cube', 'side': 5.0}, 3, 1.0, 2.5, 3.0, seed=0)
    assert run_key('simulate', sc, 0) == run_key('simulate', json.loads(json.dumps(sc)), 0)
    other = scenario_spec('a', {'type': 'cube', 'side': 5.0}, 3, 1.0, 2.5, 3.0, seed=1)
    assert len({run_key('simulate', sc, 0), run_key('simulate', other, 1), run_key('probe', sc, 0),
                run_key('simulate', sc, 0, version='x')}) == 4
    assert RunSpec('simulate', sc, 0, {'label': 1}).key == RunSpec('simulate', sc, 0, {'label': 2}).key


def test_subset_and_verdict_rules():
    assert spread_subset(list(range(10)), 3) == [0, 3, 6] and spread_subset([1, 2], None) == [1, 2]
    assert level_verdict(['reached', 'reached', 'deadlock']) == 'resolved'
    assert level_verdict(['reached', 'time_limit']) == 'unresolved'
    assert level_verdict(['not_placeable', 'reached']) == 'resolved'
    assert level_verdict(['not_placeable']) == 'not placeable'


def test_progress_line_counts_and_eta(tmp_path):
    with open(tmp_path / 'log', 'w') as fp:
        p = Progress('x', stream=fp, log_interval_s=0.0)
        p.add(4)
        p.update('reached', cached=True)
        p.update('deadlock', cached=False)
        text = p.line()
        p.close()
    assert '2/4 runs, 1 cached' in text and 'reached 1, failed 1' in text and 'ETA' in text
    assert p.eta_s() is not None and p.eta_s() >= 0


# --- tables ---------------------------------------------------------------------------------------


def test_tables_report(tmp_path):
    res = experiment('tables', '--out', str(tmp_path))
    assert res.returncode == 0, res.stderr
    for name in REPORT + ('tables_match.png',):
        assert (tmp_path / name).stat().st_size > 0
    rows = load_runs(tmp_path / 'runs.csv')
    findings = (tmp_path / 'findings.md').read_text()
    for source, count in (('Table 1', 24), ('Table 2', 72)):
        sel = [r for r in rows if r['source'] == source and r['match'] is not None]
        ok = sum(1 for r in sel if r['match'])
        assert len(sel) == count
        assert line(findings, f'- {source}:') == f'- {source}: {ok}/{len(sel)} printed values reproduced to the digit.'
    assert '- Mismatches: 0.' in findings
    worked = {r['quantity']: r for r in rows if r['source'] == 'Section 5.2'}
    assert worked['n_dyn_jam_tables']['computed_text'] == '6.28'
    assert f'gives {worked["n_dyn_jam_definition2"]["computed"]:.3f}' in findings
    summary = (tmp_path / 'summary.md').read_text()
    assert '| [0,5]^3 | 1.0 | 22.10 | 22 | 22 | yes | 14 |' in summary


# --- horizon sweep --------------------------------------------------------------------------------


def test_horizon_sweep_quick_writes_tables_and_figures(sweep):
    out, res = sweep[:2]
    for name in REPORT + ('fig2_horizon_sweep.png', 'fig3_time_jerk_vs_horizon.png'):
        assert (out / name).stat().st_size > 0, name
    assert (out / 'fig2_horizon_sweep.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    rows = load_runs(out / 'runs.csv')
    assert len(rows) == 4 and {(r['n_drones'], r['horizon']) for r in rows} == {(2, 3), (2, 5), (3, 3), (3, 5)}
    assert len(list((out / 'cache').glob('*.json'))) >= 4
    summary = (out / 'summary.md').read_text()
    assert '## Success (reached / simulated runs)' in summary and '| N \\ H | 3 | 5 |' in summary
    assert 'runs' in res.stderr and 'ETA' in res.stderr


def test_horizon_findings_come_from_runs_csv(sweep):
    out = sweep[0]
    rows = load_runs(out / 'runs.csv')
    findings = (out / 'findings.md').read_text()
    assert line(findings, '- Outcomes:') == outcome_line(rows)
    sim = simulated(rows)
    parts = []
    for n in sorted({r['n_drones'] for r in sim}):
        sel = [r for r in sim if r['n_drones'] == n]
        ok = sum(r['outcome'] == 'reached' for r in sel)
        parts.append(f'N={n}: {ok}/{len(sel)} ({100 * ok / len(sel):.0f}%)')
    assert line(findings, '- Success rate by N') == ('- Success rate by N (simulated runs, all configurations and horizons): '
                                                      + '; '.join(parts) + '.')
    k0 = [r for r in sim if r['kappa'] == 0]
    conflicted = [r for r in k0 if r['conflict_degree_t0'] > 0]
    text = line(findings, '- Horizon budget:')
    assert 'kappa(H) = floor(H dt / h_min) = 0 for H <= 16' in text
    assert (f'kappa = 0 in {len(k0)} of {len(sim)} simulated runs' in text
            and f'{len(conflicted)} of them start with a conflict' in text
            and f'{sum(r["outcome"] == "reached" for r in conflicted)} of those reached' in text)
    margin = min(r['min_separation_margin_m'] for r in sim)
    assert f'over all runs: {margin:.4f} m' in line(findings, '- Separation:')


def test_horizon_sweep_resumes_from_cache(sweep):
    out, _, before, first = sweep
    res = experiment('horizon-sweep', '--quick', '--workers', '2', '--out', str(out))
    assert res.returncode == 0, res.stderr
    s = session(out)
    same_core(first, s)
    assert s['new_runs'] == 0 and s['cache_hits'] == 4
    assert snapshot(out) == before


def test_dask_cluster_runs_the_same_runs(sweep, tmp_path):
    distributed = pytest.importorskip('dask.distributed')
    local = {r['key']: r for r in load_runs(sweep[0] / 'runs.csv')}
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=':0') as cluster:
        res = experiment('horizon-sweep', '--quick', '--limit', '1', '--scheduler', cluster.scheduler_address,
                         '--out', str(tmp_path))
    assert res.returncode == 0, res.stderr
    s = session(tmp_path)
    assert s['executor'].startswith('Dask cluster at tcp://') and s['new_runs'] == 1
    (row,) = load_runs(tmp_path / 'runs.csv')
    same_core(sweep[3], s)
    # The engine is deterministic: the same key gives the same closed loop on either executor.
    assert row['key'] in local
    for field in ('outcome', 'steps', 'min_separation_m', 'jerk_integral_m2ps5'):
        assert row[field] == local[row['key']][field], field


# --- validation -----------------------------------------------------------------------------------


def test_validation_quick_writes_report_and_figure(validation):
    out = validation[0]
    for name in REPORT + ('fig7_validation.png',):
        assert (out / name).stat().st_size > 0, name
    rows = load_runs(out / 'runs.csv')
    assert {r['config'] for r in rows} == {'[0,9]^3 r2 U3 V5', '[0,8]^3 U1 V5'}
    assert max(r['n_drones'] for r in rows) <= 3 and all(r['time_limit_s'] == 20.0 for r in rows)
    summary = (out / 'summary.md').read_text()
    assert '| configuration | controller | Qp/R |' in summary and '| [0,8]^3 U1 V5 | mpc |' in summary


def test_validation_findings_come_from_runs_csv(validation):
    out = validation[0]
    rows = load_runs(out / 'runs.csv')
    findings = (out / 'findings.md').read_text()
    assert line(findings, '- Outcomes:') == outcome_line(rows)
    text = line(findings, '- Resolved per configuration:')
    for cfg in sorted({r['config'] for r in rows}):
        sel = [r for r in rows if r['config'] == cfg]
        resolved = largest_resolved(sel, lambda ok, placed: 2 * ok > placed)
        m = re.search(re.escape(cfg) + r': ours (\d+)\+?, paper (\d+)', text)
        assert m and int(m.group(1)) == resolved and int(m.group(2)) == sel[0]['paper_resolved'], (cfg, text)
    single = [r for r in rows if r['config'] == '[0,8]^3 U1 V5' and r['n_drones'] == 1]
    ok = sum(r['outcome'] == 'reached' for r in single)
    assert f'reached the goal in {ok}/{len(single)}' in line(findings, '- [0,8]^3 U1 V5')
    assert 'seven' in findings or '7 configurations' in findings


def test_validation_resumes_from_cache(validation):
    out, _, before, first = validation
    n = len(load_runs(out / 'runs.csv'))
    res = experiment('validation', '--quick', '--workers', '1', '--out', str(out))
    assert res.returncode == 0, res.stderr
    s = session(out)
    same_core(first, s)
    assert s['new_runs'] == 0 and s['cache_hits'] == n
    assert snapshot(out) == before


# --- bad input ------------------------------------------------------------------------------------


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


@pytest.mark.parametrize('args, needle', [
    (('nonsense',), "unknown experiment 'nonsense'"),
    (('horizon-sweep', '--quick', '--workers', '0'), '--workers: must be >= 1'),
    (('horizon-sweep', '--quick', '--workers', 'two'), 'invalid int value'),
    (('validation', '--quick', '--seeds', '0'), '--seeds: must be >= 1'),
    (('validation', '--n-max', 'many'), '--n-max: expected an integer or "packing"'),
    (('validation', '--only', '[0,7]^3'), "--only: no configuration label contains '[0,7]^3'"),
    (('horizon-sweep', '--only', 'r2'), '--only: only the validation, capacity and margins experiments'),
    (('validation', '--quick', '--controllers', 'mpc,mpcc'), "--controllers: unknown controller 'mpcc'"),
    (('validation', '--quick', '--controllers', 'mpc,mpc'), '--controllers: a controller is named twice'),
    (('tables', '--controllers', 'mpc'), '--controllers: the tables experiment runs no controller'),
    (('capacity', '--only', '[0,7]^3'), "--only: no configuration label contains '[0,7]^3'"),
    (('horizon-sweep', '--quick', '--scheduler', 'tcp://127.0.0.1:{port}', '--connect-timeout', '2'),
     'cannot connect to the Dask scheduler'),
])
def test_bad_input_is_one_line_and_exit_2(args, needle, tmp_path):
    args = [a.format(port=_free_port()) for a in args]
    res = experiment(*args, '--out', str(tmp_path / 'out'), timeout=60)
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: ') and needle in lines[0], res.stderr
    assert 'Traceback' not in res.stderr


# --- capacity -------------------------------------------------------------------------------------


def test_capacity_quick_climbs_both_controllers_from_two_drones(capacity):
    out = capacity[0]
    for name in REPORT + ('capacity.png',):
        assert (out / name).stat().st_size > 0, name
    rows = load_runs(out / 'runs.csv')
    assert {(r['config'], r['controller']) for r in rows} == {(c, k) for c in ('[0,5]^3 U3 V2.5', '[0,9]^3 r2 U3 V5')
                                                              for k in ('mpc', 'coordinated')}
    assert min(r['n_drones'] for r in rows) == 2 and all(r['rule'] == 'all' for r in rows)
    # the layer is in the scenario of its runs only (the MPC alone: the validation's own scenario, the same keys)
    mpc = {(r['config'], r['n_drones'], r['seed']): r['key'] for r in rows if r['controller'] == 'mpc'}
    ctl = {(r['config'], r['n_drones'], r['seed']): r['key'] for r in rows if r['controller'] == 'coordinated'}
    assert mpc.keys() == ctl.keys() and not set(mpc.values()) & set(ctl.values())
    assert all(r['coordination_plans'] is not None for r in rows if r['controller'] == 'coordinated')
    assert all(r['coordination_plans'] in (None, '') for r in rows if r['controller'] == 'mpc')


def test_a_capacity_ladder_with_an_unresolved_n_below_its_capacity_says_both_numbers(capacity):
    """Capacity is the largest resolved N; a crowd can fail at N and arrive at N + 1, so the report gives beside it the
    largest N up to which every N resolved, and names the gap. The quick run's rows with one level made unresolved."""
    from drone_density_ros.experiments import capacity as cap
    from drone_density_ros.experiments.validation import ladder_table

    rows = load_runs(capacity[0] / 'runs.csv')
    config = '[0,5]^3 U3 V2.5'
    ours = [r for r in rows if r['config'] == config and r['controller'] == 'coordinated']
    assert sorted({r['n_drones'] for r in ours}) == [2, 3, 4] and all(r['outcome'] == 'reached' for r in ours)
    edited = [dict(r, outcome='deadlock') if r in ours and r['n_drones'] == 3 else r for r in rows]
    table = ladder_table(edited, cap.CAPACITY_CONFIGS)
    t = next(t for t in table if t['config'] == config and t['controller'] == 'coordinated')
    assert (t['resolved'], t['contiguous']) == (4, 2)
    for t in table:
        t['next'] = cap.next_level(edited, t)
    summary = cap.summary_markdown(edited, table)
    assert 'every N up to it resolved' in summary
    line = next(x for x in summary.splitlines() if x.startswith(f'| {config} | coordinated |'))
    assert '| 4 (cap) | 2 |' in line
    findings = cap.findings_markdown(edited, table)
    assert f'{config} (coordinated): capacity 4, every N up to 2 (unresolved: 3)' in findings
    assert 'unresolved N below their capacity' in cap.findings_markdown(rows, ladder_table(rows, cap.CAPACITY_CONFIGS))


def test_an_mpc_run_taken_from_its_layer_twin_is_the_mpc_alones_run(capacity):
    """Every MPC run of the quick capacity ladders that was not flown (its layer twin took no plan, ``same_run_as``)
    flown here by the engine alone from its own cached scenario: the same outcome, steps, simulated time and least
    separation. And the twins are real: each names a layer run of the same configuration, N and seed, with no plan."""
    from drone_density_ros.core.engine import simulate
    from drone_density_ros.core.scenario import scenario_from_dict

    out = capacity[0]
    rows = load_runs(out / 'runs.csv')
    by_key = {r['key']: r for r in rows}
    derived = [r for r in rows if r.get('same_run_as')]
    assert derived and capacity[3]['runs_not_flown_twin'] == len(derived)
    assert all(r['controller'] == 'mpc' for r in derived)
    for r in derived:
        twin = by_key[r['same_run_as']]
        assert twin['controller'] == 'coordinated' and int(twin['coordination_plans']) == 0
        assert (twin['config'], twin['n_drones'], twin['seed']) == (r['config'], r['n_drones'], r['seed'])
        record = json.loads((out / 'cache' / f'{r["key"]}.json').read_text())
        assert 'coordination' not in record['scenario']
        s = simulate(scenario_from_dict(record['scenario'])).summary()
        assert (s['outcome'], s['steps']) == (r['outcome'], int(r['steps'])), r['key']
        assert s['sim_time_s'] == pytest.approx(float(r['sim_time_s']), abs=1e-9)
        assert s['min_separation_m'] == pytest.approx(float(r['min_separation_m']), rel=1e-12)
        assert r['wall_time_s'] in (None, '') and r['coordination_plans'] in (None, '')


def test_only_a_layer_run_without_a_plan_stands_for_the_mpc_alone():
    from drone_density_ros.experiments.controllers import mpc_twin_result

    base = {'outcome': 'reached', 'steps': 10, 'wall_time_s': 3.0, 'step_ms_median': 4.0, 'coordination_plans': 0,
            'coordination_failed_plans': 2, 'coordination_reason': 'no plan'}
    got = mpc_twin_result(base, 'k')
    assert got == {'outcome': 'reached', 'steps': 10, 'wall_time_s': None, 'step_ms_median': None, 'same_run_as': 'k'}
    assert mpc_twin_result({**base, 'coordination_plans': 1}, 'k') is None
    assert mpc_twin_result({**base, 'outcome': 'error'}, 'k') is None


def test_an_mpc_run_waits_for_its_layer_twin_and_runs_when_the_twin_will_not(tmp_path):
    """The order of :class:`LayerTwins` on real ladders, specs and cache, with a runner that records what it is told:
    an MPC run waits for its twin, takes the result of a twin without a plan, is flown after a twin with one, is
    flown at once when the layer's ladder stopped below its N, and a wait is released when that ladder stops."""
    from drone_density_ros.experiments.cache import RunCache
    from drone_density_ros.experiments.capacity import CUBE5
    from drone_density_ros.experiments.twins import LayerTwins
    from drone_density_ros.experiments.validation import LadderPlan, _spec

    class Recorder:
        cached_only = False

        def __init__(self):
            self.cache, self.calls = RunCache(tmp_path / 'cache'), []

        def start(self, spec):
            self.calls.append(('start', spec.params['controller'], spec.params['n_drones']))

        def complete(self, spec, result):
            self.calls.append(('complete', spec.params['controller'], spec.params['n_drones'], result['same_run_as']))

    plan = LadderPlan((CUBE5,), ('mpc', 'coordinated'), (0,), 2, 20.0, rule='all', n_start=2, n_caps={CUBE5.label: 9})
    mpc, layer = plan.ladders()
    runner = Recorder()
    twins = LayerTwins([mpc, layer], runner)
    spec = {(lad.controller, n): _spec(lad, n, 0, plan) for lad in (mpc, layer) for n in range(2, 7)}
    twins.start(mpc, 2, 0, spec['mpc', 2])
    assert runner.calls == []                                            # waits for its twin
    twins.start(layer, 2, 0, spec['coordinated', 2])
    twins.finished(spec['coordinated', 2], {'outcome': 'reached', 'coordination_plans': 0})
    assert runner.calls == [('start', 'coordinated', 2), ('complete', 'mpc', 2, spec['coordinated', 2].key)]
    runner.calls.clear()
    twins.start(layer, 3, 0, spec['coordinated', 3])                     # the twin first this time
    twins.finished(spec['coordinated', 3], {'outcome': 'deadlock', 'coordination_plans': 2})
    twins.start(mpc, 3, 0, spec['mpc', 3])
    assert runner.calls == [('start', 'coordinated', 3), ('start', 'mpc', 3)]   # a plan was taken: flown
    runner.calls.clear()
    twins.start(mpc, 4, 0, spec['mpc', 4])                               # waits: the layer's ladder goes on
    assert runner.calls == [] and not twins.release()
    layer.stop_reason = '2 consecutive unresolved N'                     # ... and stops below N = 4
    assert twins.release() and runner.calls == [('start', 'mpc', 4)]
    twins.start(mpc, 5, 0, spec['mpc', 5])
    assert runner.calls[-1] == ('start', 'mpc', 5) and not twins.waiting


def test_capacity_findings_come_from_runs_csv(capacity):
    """Capacity recomputed here from runs.csv alone (every placeable seed reached, the largest such N)."""
    out = capacity[0]
    rows = load_runs(out / 'runs.csv')
    findings = (out / 'findings.md').read_text()
    assert line(findings, '- Outcomes:') == outcome_line(rows)
    text = line(findings, '- Capacity per configuration:')
    for cfg, ctl in sorted({(r['config'], r['controller']) for r in rows}):
        sel = [r for r in rows if (r['config'], r['controller']) == (cfg, ctl)]
        best = largest_resolved(sel, lambda ok, placed: ok == placed)
        m = re.search(re.escape(f'{cfg} ({ctl}): ') + r'(\d+)', text)
        assert m and int(m.group(1)) == best, (cfg, ctl, text)
    assert line(findings, '- Coordination layer against the MPC alone:')


# --- margins ---------------------------------------------------------------------------------------


def test_margins_quick_climbs_three_controllers_and_its_findings_come_from_runs_csv(margins):
    """Resolved N per controller recomputed here from runs.csv (strict majority of the placeable seeds), and the
    controllers fly different scenarios (different keys)."""
    out = margins[0]
    for name in REPORT + ('margins.png',):
        assert (out / name).stat().st_size > 0, name
    rows = load_runs(out / 'runs.csv')
    assert {r['controller'] for r in rows} == {'mpc', 'speed-margin', 'fixed-margin'}
    findings = (out / 'findings.md').read_text()
    assert line(findings, '- Outcomes:') == outcome_line(rows)
    text = line(findings, '- Resolved N per configuration (mpc / speed-margin / fixed-margin):')
    best = {}
    for cfg in dict.fromkeys(r['config'] for r in rows):
        for ctl in ('mpc', 'speed-margin', 'fixed-margin'):
            sel = [r for r in rows if (r['config'], r['controller']) == (cfg, ctl)]
            best[(cfg, ctl)] = largest_resolved(sel, lambda ok, placed: 2 * ok > placed)
        m = re.search(re.escape(f'{cfg}: ') + r'(\d+)\+? / (\d+)\+? / (\d+)', text)
        assert m and tuple(map(int, m.groups())) == tuple(best[(cfg, c)] for c in ('mpc', 'speed-margin',
                                                                                    'fixed-margin')), (cfg, text)
        # the fixed braking margin (V^2 / U on top) holds fewer drones than the speed-dependent one
        assert best[(cfg, 'fixed-margin')] < best[(cfg, 'speed-margin')], (cfg, best)
    unsafe = sum(1 for r in rows if (r['violations'] or 0) + (r['airspace_violations'] or 0))
    assert line(findings, '- Separation or airspace violations') == \
        f'- Separation or airspace violations in continuous time: {unsafe} of {len(rows)} runs.'
    assert unsafe == 0
    # time to goal where both reached, recomputed
    ref = {(r['config'], r['n_drones'], r['seed']): r for r in rows if r['controller'] == 'mpc' and r['outcome'] == 'reached'}
    pairs = [(ref[k], r) for r in rows if r['controller'] == 'speed-margin' and r['outcome'] == 'reached'
             for k in [(r['config'], r['n_drones'], r['seed'])] if k in ref]
    assert f'over {len(pairs)} runs' in line(findings, '- speed-margin against mpc:')
    keys = {r['controller']: set() for r in rows}
    for r in rows:
        keys[r['controller']].add(r['key'])
    assert not keys['mpc'] & keys['speed-margin'] and not keys['speed-margin'] & keys['fixed-margin']


def test_ladder_rule_all_needs_every_placeable_seed():
    from drone_density_ros.experiments.validation import level_verdict

    assert level_verdict(['reached', 'reached', 'not_placeable'], 'all') == 'resolved'
    assert level_verdict(['reached', 'reached', 'deadlock'], 'all') == 'unresolved'
    assert level_verdict(['reached', 'reached', 'deadlock'], 'majority') == 'resolved'
    with pytest.raises(ValueError, match='rule'):
        level_verdict(['reached'], 'most')



def test_horizon_sweep_with_both_controllers_reports_them_side_by_side(tmp_path):
    """--controllers mpc,coordinated: every run of the plan once per controller, a section each, and the comparison
    (failures per controller, the runs one resolved and the other not) recomputed here from runs.csv."""
    out = tmp_path / 'hs2'
    res = experiment('horizon-sweep', '--quick', '--workers', '2', '--controllers', 'mpc,coordinated', '--out', str(out),
                     '--no-progress')
    assert res.returncode == 0, res.stderr
    rows = load_runs(out / 'runs.csv')
    by = {c: [r for r in rows if r['controller'] == c] for c in ('mpc', 'coordinated')}
    assert len(by['mpc']) == len(by['coordinated']) == len(rows) // 2 > 0
    findings = (out / 'findings.md').read_text()
    assert findings.count('# Findings: horizon sweep -- controller: ') == 2
    for c, sel in by.items():
        failed = sum(r['outcome'] in ('deadlock', 'time_limit', 'infeasible') for r in sel)
        assert line(findings, f'- {c}: ').startswith(f'- {c}: {failed} of {len(simulated(sel))} simulated runs failed')
    ident = ('radius_m', 'v_max_mps', 'u_max_mps2', 'n_drones', 'horizon', 'seed')
    alone = {tuple(r[k] for k in ident): r['outcome'] for r in by['mpc']}
    won = sum(alone[tuple(r[k] for k in ident)] != 'reached' and r['outcome'] == 'reached' for r in by['coordinated'])
    lost = sum(alone[tuple(r[k] for k in ident)] == 'reached' and r['outcome'] != 'reached' for r in by['coordinated'])
    assert f'the layer resolved {won} runs the MPC alone did not, lost {lost} it resolved' in findings
    assert (out / 'fig2_horizon_sweep_coordinated.png').stat().st_size > 0


def test_cached_only_reports_what_is_finished_and_starts_nothing(capacity, tmp_path):
    """--cached-only on a copy of the quick capacity folder with one run's cache file removed: no run is started,
    that run's level is left out (a level with a seed missing is no verdict), the rest is reported as before."""
    import shutil

    src = capacity[0]
    out = tmp_path / 'cap'
    shutil.copytree(src, out)
    rows = load_runs(src / 'runs.csv')
    top = max((r for r in rows if r['config'] == '[0,5]^3 U3 V2.5' and r['controller'] == 'mpc'),
              key=lambda r: r['n_drones'])
    (out / 'cache' / f'{top["key"]}.json').unlink()
    res = experiment('capacity', '--quick', '--cached-only', '--workers', '1', '--out', str(out), '--no-progress')
    assert res.returncode == 0, res.stderr
    s = session(out)
    same_core(capacity[3], s)
    assert s['new_runs'] == 0 and s['skipped_uncached'] == 1 and '1 runs not cached were left out' in res.stderr
    after = load_runs(out / 'runs.csv')
    gone = {(r['config'], r['controller'], r['n_drones']) for r in rows} - {(r['config'], r['controller'], r['n_drones'])
                                                                             for r in after}
    assert gone == {('[0,5]^3 U3 V2.5', 'mpc', top['n_drones'])}
    assert 'incomplete' in (out / 'summary.md').read_text()


# --- disturbance (issue 18) ------------------------------------------------------------------------


@pytest.fixture(scope='module')
def disturbance(tmp_path_factory):
    return quick_report(tmp_path_factory, 'disturbance')


def test_disturbance_quick_robust_is_safe_the_trusting_controller_is_not_and_the_report_says_so(disturbance):
    """Recomputed from runs.csv here: unsafe = any violation or a negative continuous-time margin."""
    out = disturbance[0]
    for name in REPORT + ('disturbance.png',):
        assert (out / name).stat().st_size > 0, name
    rows = load_runs(out / 'runs.csv')
    findings = (out / 'findings.md').read_text()
    assert line(findings, '- Outcomes:') == outcome_line(rows)

    def unsafe(r):
        margin = min(r['min_separation_margin_ct_m'], r['min_clearance_margin_ct_m'])
        return bool(r['violations'] or r['airspace_violations'] or margin < -1e-9)

    sims = [r for r in rows if r['kind'] == 'simulate' and r['outcome'] != 'not_placeable']
    for controller in ('robust', 'trusting', 'exact'):
        sel = [r for r in sims if r['controller'] == controller]
        assert sel, controller
        text = line(findings, f'- {controller}: ')
        assert text.startswith(f'- {controller}: {sum(map(unsafe, sel))} of {len(sel)} runs with a'), text
    assert not any(unsafe(r) for r in rows if r['controller'] in ('robust', 'exact'))
    assert any(unsafe(r) for r in sims if r['controller'] == 'trusting')      # the need, in the quick mode already
    # every configuration flew the same drones three ways (one placement, listed in each run's scenario)
    cells = {}
    for r in sims:
        cells.setdefault((r['n_drones'], r['w_max_mps2'], r['noise'], r['seed']), set()).add(r['controller'])
    assert all(c in ({'exact'}, {'robust', 'trusting', 'exact'}) for c in cells.values()), cells
    waves = [r for r in rows if r['kind'] == 'wave']
    assert {r['controller'] for r in waves} == {'robust', 'trusting'}
    for r in waves:
        hops, onset = json.loads(r['wave_hops']), json.loads(r['wave_onset_s'])
        assert hops[0] == 0 and len(hops) == len(onset) == r['n_drones'] and r['wave_unperturbed_outcome']


def test_disturbance_resumes_from_its_cache(disturbance, tmp_path):
    out, _, files, first = disturbance
    res = experiment('disturbance', '--quick', '--workers', '1', '--out', str(out))
    assert res.returncode == 0, res.stderr
    second = session(out)
    same_core(first, second)
    assert second['new_runs'] == 0 and snapshot(out) == files
