"""ROS 2 nodes: thin rclpy adapters over :mod:`rgpc_ros.core` (all numerics live there),
:mod:`rgpc_ros.io` (recordings) and the rclpy-free ROS contract (:mod:`rgpc_ros.interface`,
:mod:`rgpc_ros.validation`, :mod:`rgpc_ros.intake`, :mod:`rgpc_ros.cdr`); the only modules of
the package that import rclpy."""
