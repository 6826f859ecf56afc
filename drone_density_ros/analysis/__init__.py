"""analysis layer of drone_density_ros."""
