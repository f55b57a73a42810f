"""The ROS 2 nodes: one per module, each a thin ``main`` over the ROS-free core (docs/nodes.md)."""
