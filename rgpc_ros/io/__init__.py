"""Recordings and the files a run leaves: the MCAP writer and the one reader of MCAP files and
rosbag2 directories (:mod:`.recording`, rosbag2's conventions), the loop's signals read back
from any recording (:mod:`.mapping`: which topics, this package's or a rig's; :mod:`.replay`:
the samples), the snapshot buffer (:mod:`.snapshot`) and the loop's clock from recorded stamps
(:mod:`.loop_time`).

Knows the ROS contract (:mod:`rgpc_ros.interface`: topic names, stamps k·Te; message
definitions from ``AMENT_PREFIX_PATH``) but never imports rclpy: the nodes
(:mod:`rgpc_ros.nodes`) and the CLI (:mod:`rgpc_ros.cli`) are its users.
"""
