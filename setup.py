"""ament_python build of drone_density_ros (colcon: `colcon build`; here: `make setup`)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'drone_density_ros'

#: Executables installed to lib/drone_density_ros/ (where `ros2 run` looks) -> module:function.
EXECUTABLES = {
    'bounds': 'drone_density_ros.cli.bounds:entry',
    'simulate': 'drone_density_ros.cli.simulate:entry',
    'bench': 'drone_density_ros.cli.bench:entry',
    'drone_sim': 'drone_density_ros.nodes.drone_sim:entry',
    'coordinator': 'drone_density_ros.nodes.coordinator:entry',
    'monitor': 'drone_density_ros.nodes.monitor:entry',
    'sim_clock': 'drone_density_ros.nodes.sim_clock:entry',
    'swarm': 'drone_density_ros.nodes.swarm:entry',
    'bench_graph': 'drone_density_ros.cli.bench_graph:entry',
    'recorder': 'drone_density_ros.nodes.recorder:entry',
    'replay': 'drone_density_ros.nodes.replay:entry',
    'rerun_bridge': 'drone_density_ros.nodes.rerun_bridge:entry',
    'analyze': 'drone_density_ros.cli.analyze:entry',
    'bag_check': 'drone_density_ros.cli.bag_check:entry',
    'experiment': 'drone_density_ros.cli.experiment:entry',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, PACKAGE + '.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + PACKAGE + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='drone_density_ros developers',
    maintainer_email='dev@drone-density-ros.org',
    description='Limits on drone density in bounded airspace as ROS 2 software (Drones 2026, 10, 139).',
    license='Apache-2.0',
    entry_points={'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()]},
)
