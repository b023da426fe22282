"""ROS 2 glue of the node: parameters, message checks, diagnostics (imports rclpy messages).

Kept apart from the numerical core (``model``, ``optimize``, ``solver``), which
imports no ROS at all.
"""
