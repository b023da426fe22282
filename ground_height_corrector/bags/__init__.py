"""ROS 2 bags in rosbag2's MCAP storage layout, written and read without rosbag2.

``definitions`` finds the installed message definitions, ``writer`` writes the file,
``recorder`` is a node that records topics into it, ``reader`` reads it back into
ROS messages. The offline replay through the solver is ``ground_height_corrector.replay``.
"""
