"""Perception half of one robot's graph on a robot with apt ROS (`ros2 launch evlc_ros ...`).

    ros2 launch evlc_ros sensing.launch.py robot:=robot1 video_device:=/dev/video0

Starts usb_cam (RGB), event_publisher (Metavision camera), decoder and landmark in the
robot's namespace, with parameters from config/<robot>.yaml when that file exists. The
whole graph (acting and decision nodes too) is robots.launch.py; without apt ROS,
evlc-bringup does the same.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

NODES = ('usb_cam', 'event_publisher', 'decoder', 'landmark')


def _nodes(context, *args, **kwargs):
    robot = LaunchConfiguration('robot').perform(context)
    share = get_package_share_directory('evlc_ros')
    params = []
    robot_yaml = os.path.join(share, 'config', f'{robot}.yaml')
    if os.path.exists(robot_yaml):
        params.append(robot_yaml)
    overrides = {
        'usb_cam': {'video_device': LaunchConfiguration('video_device').perform(context)},
        'event_publisher': {'backend': LaunchConfiguration('event_backend').perform(context)},
    }
    return [
        Node(
            package='evlc_ros',
            executable=name,
            name=name,
            namespace=robot,
            parameters=[*params, overrides.get(name, {})],
            output='screen',
            emulate_tty=True,
        )
        for name in NODES
    ]


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument('robot', default_value='robot1', description='namespace'),
            DeclareLaunchArgument('video_device', default_value='/dev/video0'),
            DeclareLaunchArgument(
                'event_backend', default_value='metavision', description='metavision|raw|bag'
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
