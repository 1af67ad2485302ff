"""ROS 2 nodes: thin rclpy adapters over :mod:`rgpc_ros.core` (all numerics live there)."""
