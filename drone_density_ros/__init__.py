"""drone_density_ros: the limits on drone density in bounded airspace (Drones 2026, 10, 139) as ROS 2 software.

Layers: :mod:`.core` (pure Python: domain, dynamics, scenario, bounds, MPC, engine),
:mod:`.nodes` (thin rclpy adapters), :mod:`.io` (MCAP bags), :mod:`.analysis` and
:mod:`.experiments`; :mod:`.cli` holds the command-line tools.
"""

__version__ = '0.1.0'
