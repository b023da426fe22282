"""Start the ground_height_corrector node with its packaged parameters.

    ros2 launch ground_height_corrector ground_height_corrector.launch.py \
        namespace:=robot surface_topic:=/perception/foothold

The arguments (doc/launch.md lists them with their defaults): ``params_file``, the
topic each input and the output is remapped to, ``robot_state_source`` (where the robot
state comes from), ``autostart`` (false: the node waits
for a lifecycle manager to configure and activate it) and ``namespace``. A remapping
renames the node's default topic name (the ``node.*_topic`` value of the packaged
parameters file); a parameters file that renames a topic itself needs no remapping.
The node's section of the parameters file applies in any namespace
(``ground_height_corrector.ros.launch_params``).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'ground_height_corrector'
EXECUTABLE = 'ground_height_corrector_node'
# The node's default topic names (node.*_topic in config/ground_height_corrector.yaml),
# by the launch argument that remaps each.
REMAPPED = {
    'surface_topic': 'surface_estimate',
    'walking_topic': 'walking_parameters',
    'touchdown_topic': 'touchdown',
    'robot_state_topic': 'robot_state',
    'odometry_topic': 'odometry',
    'imu_topic': 'imu',
    'output_topic': 'corrected_surface',
}
STATE_SOURCES = ('topic', 'odometry_imu')      # node.robot_state_source


def _node(context):
    from ground_height_corrector.ros.launch_params import any_namespace
    params_file = any_namespace(LaunchConfiguration('params_file').perform(context))
    autostart = LaunchConfiguration('autostart').perform(context).strip().lower()
    if autostart not in ('true', 'false'):
        raise ValueError(f"autostart:={autostart!r}: expected 'true' or 'false'")
    source = LaunchConfiguration('robot_state_source').perform(context).strip()
    if source and source not in STATE_SOURCES:
        raise ValueError(f'robot_state_source:={source!r}: expected one of {STATE_SOURCES} '
                         'or empty (the parameters file decides)')
    overrides = {'node.autostart': autostart == 'true'}
    if source:
        overrides['node.robot_state_source'] = source
    return [Node(
        package=PACKAGE,
        executable=EXECUTABLE,
        name=PACKAGE,
        namespace=LaunchConfiguration('namespace'),
        output='screen',
        parameters=[params_file, overrides],
        remappings=[(default, LaunchConfiguration(argument))
                    for argument, default in REMAPPED.items()],
    )]


def generate_launch_description():
    """Declare the arguments and the node."""
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution(
                [FindPackageShare(PACKAGE), 'config', 'ground_height_corrector.yaml']),
            description='ROS 2 parameters file of the node'),
        DeclareLaunchArgument(
            'autostart', default_value='true',
            description='configure and activate at start (node.autostart)'),
        DeclareLaunchArgument(
            'namespace', default_value='',
            description='namespace of the node and of its relative topic names'),
        DeclareLaunchArgument(
            'surface_topic', default_value='surface_estimate',
            description='input: perceived foothold height (PoseWithCovarianceStamped)'),
        DeclareLaunchArgument(
            'walking_topic', default_value='walking_parameters',
            description='input: labelled walking parameters (Float64MultiArray)'),
        DeclareLaunchArgument(
            'touchdown_topic', default_value='touchdown',
            description='input: measured foothold heights (PointStamped)'),
        DeclareLaunchArgument(
            'robot_state_topic', default_value='robot_state',
            description='input: labelled robot state (Float64MultiArray)'),
        DeclareLaunchArgument(
            'robot_state_source', default_value='',
            description='node.robot_state_source: topic (robot_state_topic) or odometry_imu '
                        '(odometry_topic, imu_topic); empty: as the parameters file says'),
        DeclareLaunchArgument(
            'odometry_topic', default_value='odometry',
            description='input: base odometry (nav_msgs/Odometry), with odometry_imu'),
        DeclareLaunchArgument(
            'imu_topic', default_value='imu',
            description='input: trunk IMU (sensor_msgs/Imu), with odometry_imu'),
        DeclareLaunchArgument(
            'output_topic', default_value='corrected_surface',
            description='output: the height to plan with (PoseWithCovarianceStamped)'),
        OpaqueFunction(function=_node),
    ])
