"""The ROS-free parts the node is made of: answer policy, estimate dispatcher, stats, log.

Each part has one job and is tested without ROS (fake solver, fake clock). Imports
run one way: ``model`` -> ``optimize`` -> ``solver`` -> ``runtime`` -> ``ros`` and
``node``; nothing here imports rclpy.
"""
