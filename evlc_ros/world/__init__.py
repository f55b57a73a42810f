"""The simulated multi-robot world, ROS-free: state, geometry, simulated sensors and devices.

See docs/world.md. The world node (evlc_ros/nodes/world.py) runs it on the ROS graph.
"""
