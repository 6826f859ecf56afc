"""Launch the drone_density_ros graph from a scenario file (full ROS 2 installs with launch_ros).

    ros2 launch drone_density_ros swarm.launch.py scenario:=/path/to/scenario.yaml clock:=lockstep

The graph is drone_density_ros.nodes.graph.graph_spec, the one `ros2 run drone_density_ros swarm`
brings up (one drone_sim per drone in namespace drone_<i>, coordinator, monitor, sim_clock,
optionally the recorder); this file only translates each of its nodes into a launch_ros Node.
There is no bring-up supervisor here: the clock starts once the nodes that must see the first
tick listen (it waits for no supervisor's go), and the graph does not stop on its own.
Namespaces are given relative, so a pushed namespace prefixes them.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _graph(context):
    from drone_density_ros.core.scenario import load_scenario
    from drone_density_ros.nodes.graph import PACKAGE, GraphOptions, graph_spec

    def arg(name):
        return LaunchConfiguration(name).perform(context)

    path = os.path.abspath(arg('scenario'))
    options = GraphOptions(clock=arg('clock'), rate=float(arg('rate')), odom_rate_hz=float(arg('odom_rate')) or None,
                           solver=arg('solver') or None, record=arg('record').lower() in ('1', 'true', 'yes'),
                           output_dir=arg('out'), drones=arg('drones'))
    spec = graph_spec(path, load_scenario(path), options)
    return [Node(package=PACKAGE, executable=s.executable, name=s.name, namespace=s.namespace.lstrip('/') or None,
                 parameters=[dict(s.parameters)], remappings=list(s.remappings))
            for s in spec.nodes]


def generate_launch_description():
    default = os.path.join(get_package_share_directory('drone_density_ros'), 'config', 'default.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value=default, description='scenario YAML file'),
        DeclareLaunchArgument('clock', default_value='lockstep', description='lockstep or realtime'),
        DeclareLaunchArgument('rate', default_value='1.0', description='real-time factor (realtime clock)'),
        DeclareLaunchArgument('odom_rate', default_value='0', description='odometry rate [Hz] in realtime mode '
                              '(physics step 1/rate); 0: the control rate'),
        DeclareLaunchArgument('solver', default_value='', description="override the scenario's MPC back-end (fast, exact)"),
        DeclareLaunchArgument('record', default_value='true', description='start the MCAP recorder'),
        DeclareLaunchArgument('out', default_value='runs', description='recorder output folder (the bag is OUT/bag)'),
        DeclareLaunchArgument('drones', default_value='plan', description='how the drones take commands: plan or '
                              'setpoint (real time only)'),
        OpaqueFunction(function=_graph),
    ])
