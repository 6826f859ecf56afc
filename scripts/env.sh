# Source this file (bash): puts the venv, the colcon install/ prefixes and the ament index on
# the environment, so `ros2 run drone_density_ros <exe>` and ament_index_python work.
_dd_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export PATH="$_dd_root/.venv/bin:$PATH:$_dd_root/scripts/bin"
export AMENT_PREFIX_PATH="$_dd_root/install/drone_density_ros:$_dd_root/install/tf2_msgs:$_dd_root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export PYTHONPATH="$_dd_root/build/drone_density_ros:$_dd_root/install/drone_density_ros/lib/python3.11/site-packages:$_dd_root/install/tf2_msgs/lib/python3.11/site-packages${PYTHONPATH:+:$PYTHONPATH}"
export LD_LIBRARY_PATH="$_dd_root/install/tf2_msgs/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export PYTHONNOUSERSITE=1
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
unset _dd_root
