"""Launch the drone_density_ros graph from a scenario file (full ROS 2 installs with launch_ros).

    ros2 launch drone_density_ros swarm.launch.py scenario:=/path/to/scenario.yaml clock:=lockstep

Generates the same graph as `ros2 run drone_density_ros swarm` (one drone_sim per drone in
namespace drone_<i>, coordinator, monitor, sim_clock, optionally the recorder), without the
bring-up's supervisor: it does not stop on its own.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _graph(context):
    from drone_density_ros.core.scenario import load_scenario

    path = LaunchConfiguration('scenario').perform(context)
    clock = LaunchConfiguration('clock').perform(context)
    rate = float(LaunchConfiguration('rate').perform(context))
    record = LaunchConfiguration('record').perform(context).lower() in ('1', 'true', 'yes')
    out = LaunchConfiguration('out').perform(context)
    sc = load_scenario(path)
    lock = clock == 'lockstep'
    common = {'scenario': path, 'use_sim_time': True}
    nodes = [Node(package='drone_density_ros', executable='drone_sim', name='drone_sim', namespace=f'drone_{i}',
                  parameters=[{**common, 'drone_id': i, 'lockstep': lock, 'physics_dt': sc.dt, 'control_dt': sc.dt}])
             for i in range(sc.n)]
    nodes += [
        Node(package='drone_density_ros', executable='coordinator', name='coordinator',
             parameters=[{**common, 'lockstep': lock}]),
        Node(package='drone_density_ros', executable='monitor', name='monitor', parameters=[{**common, 'lockstep': lock}]),
        Node(package='drone_density_ros', executable='sim_clock', name='sim_clock',
             parameters=[{'scenario': path, 'use_sim_time': False, 'mode': clock, 'rate': rate,
                          'wait_for_subscribers': ['/coordinator/stats:1']}]),
    ]
    if record:
        nodes.append(Node(package='drone_density_ros', executable='recorder', name='recorder',
                          parameters=[{'use_sim_time': True, 'output_dir': out, 'bag_name': 'bag'}]))
    return nodes


def generate_launch_description():
    default = os.path.join(get_package_share_directory('drone_density_ros'), 'config', 'default.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value=default, description='scenario YAML file'),
        DeclareLaunchArgument('clock', default_value='lockstep', description='lockstep or realtime'),
        DeclareLaunchArgument('rate', default_value='1.0', description='real-time factor (realtime clock)'),
        DeclareLaunchArgument('record', default_value='true', description='start the MCAP recorder'),
        DeclareLaunchArgument('out', default_value='runs', description='recorder output folder'),
        OpaqueFunction(function=_graph),
    ])
