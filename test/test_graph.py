"""The one graph specification (nodes.graph): what swarm, the composed mode and the launch file bring up."""

import importlib.util
import sys
import types

import pytest

from conftest import CONFIG, ROOT
from drone_density_ros.core.scenario import load_scenario
from drone_density_ros.nodes.graph import START_TOPIC, GraphOptions, graph_spec

SCENARIO = str(CONFIG / 'paper_cube5_n4.yaml')


def old_swarm_specs(sc, clock='lockstep', rate=1.0, odom_rate=None, solver=None, record=False, out='/out'):
    """What swarm brought up before nodes.graph (swarm.node_specs plus run_swarm's additions), names made relative;
    since the two drone contracts, each drone_sim's contract and the coordinator told it (plan)."""
    lock = clock == 'lockstep'
    physics_dt = sc.dt if (lock or not odom_rate) else 1.0 / odom_rate
    common = {'scenario': SCENARIO, 'use_sim_time': True}
    specs = [{'exe': 'drone_sim', 'name': 'drone_sim', 'ns': f'/drone_{i}',
              'params': {**common, 'contract': 'plan', 'drone_id': i, 'lockstep': lock, 'physics_dt': physics_dt,
                         'control_dt': sc.dt}}
             for i in range(sc.n)]
    extra = {'solver': solver} if solver else {}
    specs.append({'exe': 'coordinator', 'name': 'coordinator', 'ns': '/',
                  'params': {**common, **extra, 'lockstep': lock, 'drone_contract': 'plan'}})
    specs.append({'exe': 'monitor', 'name': 'monitor', 'ns': '/',
                  'params': {**common, **extra, 'lockstep': lock, 'history_qos': True}})
    rec = int(record)
    waits = [f'/coordinator/stats:{2 + rec}', f'/monitor/summary:{1 + rec}', f'/monitor/outcome:{1 + rec}']
    odom_listeners = 3 + int(lock) + rec
    waits += [f'/drone_{i}/odom:{odom_listeners}' for i in range(sc.n)] + [f'/drone_{i}/cmd_accel:{1 + rec}' for i in range(sc.n)]
    waits += [f'/drone_{i}/cmd_plan:{1 + rec}' for i in range(sc.n)]
    if rec:
        from drone_density_ros.nodes.monitor import FLOAT_TOPICS
        waits += ['/monitor/markers:1', '/tf:1', '/coordinator/solve_time_ms:1', '/coordinator/status:1']
        waits += [f'/drone_{i}/plan:1' for i in range(sc.n)] + [f'/monitor/{k}:1' for k in FLOAT_TOPICS]
    specs.append({'exe': 'sim_clock', 'name': 'sim_clock', 'ns': '/',
                  'params': {'scenario': SCENARIO, 'use_sim_time': False, 'mode': clock, 'rate': rate,
                             'wait_for_subscribers': [w if w.startswith('/tf:') else w.lstrip('/') for w in waits],
                             'publish_period_s': max(1e-4, min(1.0, physics_dt / (2.0 * rate))),
                             'start_topic': START_TOPIC}})
    if record:
        specs.append({'exe': 'recorder', 'name': 'recorder', 'ns': '/',
                      'params': {'use_sim_time': True, 'output_dir': out, 'bag_name': 'bag', 'scenario': SCENARIO}})
    return specs


@pytest.mark.parametrize('kw', [{}, {'record': True}, {'clock': 'realtime', 'rate': 4.0, 'odom_rate': 50.0},
                                {'clock': 'realtime', 'solver': 'exact', 'record': True}])
def test_swarm_graph_is_what_swarm_brought_up_before(kw):
    sc = load_scenario(SCENARIO)
    opts = GraphOptions(clock=kw.get('clock', 'lockstep'), rate=kw.get('rate', 1.0), odom_rate_hz=kw.get('odom_rate'),
                        solver=kw.get('solver'), record=kw.get('record', False), output_dir='/out', supervisor=True)
    spec = graph_spec(SCENARIO, sc, opts)
    got = [{'exe': s.executable, 'name': s.name, 'ns': s.namespace, 'params': s.parameters} for s in spec.nodes]
    assert got == old_swarm_specs(sc, **kw)
    assert all(s.remappings == () for s in spec.nodes)


def test_swarm_cli_options_make_the_graph_options():
    from drone_density_ros.nodes.swarm import build_parser, graph_options

    args = build_parser().parse_args([SCENARIO, '--clock', 'realtime', '--rate', '2', '--odom-rate', '50', '--solver',
                                      'exact', '--no-record'])
    assert graph_options(args, '/o') == GraphOptions(clock='realtime', rate=2.0, odom_rate_hz=50.0, solver='exact',
                                                     record=False, output_dir='/o', supervisor=True)


def test_start_order_labels_and_composed_order():
    sc = load_scenario(SCENARIO)
    spec = graph_spec(SCENARIO, sc, GraphOptions(record=True, supervisor=True))
    assert [s.label for s in spec.nodes] == [f'drone_{i}/drone_sim' for i in range(sc.n)] + \
        ['coordinator', 'monitor', 'sim_clock', 'recorder']
    assert [s.label for s in spec.composed()] == ['coordinator', 'sim_clock'] + \
        [f'drone_{i}/drone_sim' for i in range(sc.n)] + ['monitor']
    assert [s.label for s in spec.own_processes()] == ['recorder']


def test_without_a_supervisor_the_clock_waits_for_the_graph_only():
    sc = load_scenario(SCENARIO)
    clock = graph_spec(SCENARIO, sc, GraphOptions()).nodes[-1]
    assert clock.executable == 'sim_clock' and 'start_topic' not in clock.parameters
    waits = clock.parameters['wait_for_subscribers']
    assert waits[:1] == ['coordinator/stats:1'] and not any(w.startswith('monitor/') for w in waits)
    assert 'drone_0/odom:3' in waits and 'drone_3/cmd_accel:1' in waits      # coordinator, monitor, clock
    rec = graph_spec(SCENARIO, sc, GraphOptions(clock='realtime', record=True)).nodes
    assert 'monitor/outcome:1' in rec[-2].parameters['wait_for_subscribers'] and 'drone_0/odom:3' in \
        rec[-2].parameters['wait_for_subscribers']                            # coordinator, monitor, recorder
    assert rec[-1].parameters['scenario'] == SCENARIO


def test_process_command_line_of_a_node():
    from drone_density_ros.nodes.bringup import ros_arguments
    from drone_density_ros.nodes.graph import NodeSpec

    spec = NodeSpec('drone_sim', 'drone_sim', '/drone_2', {'drone_id': 2, 'lockstep': True, 'physics_dt': 0.02,
                                                           'start': [1, 2.5, 3], 'waits': ['a:1', 'b:2']},
                    remappings=(('odom', 'odometry'),))
    assert ros_arguments(spec) == ['--ros-args', '-r', '__node:=drone_sim', '-r', '__ns:=/drone_2', '-p', 'drone_id:=2',
                                   '-p', 'lockstep:=true', '-p', 'physics_dt:=0.02', '-p', 'start:=[1.0,2.5,3.0]',
                                   '-p', "waits:=['a:1','b:2']", '-r', 'odom:=odometry']


# -- the launch file -------------------------------------------------------------------------------------

def load_launch_file(monkeypatch):
    """launch/swarm.launch.py with stand-ins for launch and launch_ros (not installable here) that record
    what the file builds."""
    launch = types.ModuleType('launch')
    launch.LaunchDescription = lambda actions: list(actions)
    actions = types.ModuleType('launch.actions')

    class DeclareLaunchArgument:
        def __init__(self, name, default_value=None, description=''):
            self.name, self.default_value = name, default_value

    class OpaqueFunction:
        def __init__(self, function):
            self.function = function

    actions.DeclareLaunchArgument, actions.OpaqueFunction = DeclareLaunchArgument, OpaqueFunction
    substitutions = types.ModuleType('launch.substitutions')

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]

    substitutions.LaunchConfiguration = LaunchConfiguration
    launch_ros = types.ModuleType('launch_ros')
    ros_actions = types.ModuleType('launch_ros.actions')

    class Node:
        def __init__(self, **kwargs):
            self.kwargs = kwargs

    ros_actions.Node = Node
    for name, module in (('launch', launch), ('launch.actions', actions), ('launch.substitutions', substitutions),
                         ('launch_ros', launch_ros), ('launch_ros.actions', ros_actions)):
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('swarm_launch', ROOT / 'launch' / 'swarm.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module, DeclareLaunchArgument, OpaqueFunction


@pytest.mark.parametrize('given,options', [
    ({}, GraphOptions(record=True, output_dir='runs')),
    ({'clock': 'realtime', 'rate': '2.5', 'odom_rate': '50', 'record': 'false', 'solver': 'exact'},
     GraphOptions(clock='realtime', rate=2.5, odom_rate_hz=50.0, solver='exact', record=False, output_dir='runs')),
])
def test_launch_file_translates_the_graph_spec_into_launch_ros_nodes(monkeypatch, given, options):
    module, Declare, Opaque = load_launch_file(monkeypatch)
    description = module.generate_launch_description()
    context = {a.name: a.default_value for a in description if isinstance(a, Declare)}
    context.update(given, scenario=SCENARIO)
    function = [a for a in description if isinstance(a, Opaque)][0].function
    launched = [n.kwargs for n in function(context)]
    expected = graph_spec(SCENARIO, load_scenario(SCENARIO), options).nodes
    assert launched == [{'package': 'drone_density_ros', 'executable': s.executable, 'name': s.name,
                         'namespace': s.namespace.lstrip('/') or None, 'parameters': [s.parameters],
                         'remappings': list(s.remappings)} for s in expected]
    assert launched[0]['namespace'] == 'drone_0' and launched[-1 if not options.record else -2]['executable'] == 'sim_clock'


def test_launch_file_has_no_graph_of_its_own():
    source = (ROOT / 'launch' / 'swarm.launch.py').read_text()
    assert 'graph_spec(' in source
    for literal in ("'wait_for_subscribers'", "'drone_id'", "'physics_dt'", "'use_sim_time'", "executable='"):
        assert literal not in source, literal
