"""The robot's step loop, ROS-free: step timing, the step's bookkeeping (docs/loop.md)."""
