"""The rclpy side of the node: inputs, outputs, parameters and the /diagnostics status.

Everything below (``model``, ``optimize``, ``solver``, ``checks``, ``runtime``)
imports no ROS; ``node`` wires these parts to one rclpy Node.
"""
