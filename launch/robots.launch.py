"""The whole graph of N robots on machines with apt ROS (`ros2 launch evlc_ros robots.launch.py`).

    ros2 launch evlc_ros robots.launch.py backend:=hardware robot_ids:=2   # on rover 2
    ros2 launch evlc_ros robots.launch.py backend:=sim robots:=3           # the simulated world

The same graph evlc-bringup starts, from the same configuration: each robot's nodes in
namespace /robot<n> with the parameters of config/bringup/<backend>.yaml and
config/robots/robot<n>.yaml (evlc_ros.cli.bringup.robot_params resolves both, so the launch
file and the in-repo bring-up cannot disagree). backend sim adds the world node (lockstep,
use_sim_time); backend hardware adds a step_clock unless step_clock:=false (one per fleet).
"""

import os
import tempfile

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from evlc_ros.cli.bringup import ROBOT_NODES, robot_params
from evlc_ros.loop.step import namespace

NODES = ('turntable', 'led_communication_node', 'usb_cam', 'landmark', 'event_publisher',
         'decoder', 'integration_msg_node', 'policypi', 'world', 'step_clock')  # fmt: skip


def _arg(context, name):
    return LaunchConfiguration(name).perform(context)


def _nodes(context, *args, **kwargs):
    backend = _arg(context, 'backend')
    mode = _arg(context, 'mode')
    period = int(_arg(context, 'base_period_us'))
    ids = [int(i) for i in _arg(context, 'robot_ids').split(',') if i.strip()]
    ids = ids or list(range(1, int(_arg(context, 'robots')) + 1))
    device_dir = os.path.join(tempfile.gettempdir(), 'evlc_world')
    sim = backend == 'sim'
    subs = {'mode': mode, 'seed': int(_arg(context, 'seed')), 'base_period_us': period,
            'device_dir': device_dir, 'use_sim_time': 'true' if sim else 'false'}  # fmt: skip
    actions = []
    if sim:
        actions.append(Node(
            package='evlc_ros', executable='world', name='world', output='screen',
            parameters=[{'mode': mode, 'n_robots': len(ids), 'base_period_us': period,
                         'device_dir': device_dir, 'episodes': int(_arg(context, 'episodes')),
                         'seed': int(_arg(context, 'seed'))}],
        ))  # fmt: skip
    elif backend == 'hardware' and _arg(context, 'step_clock') == 'true':
        actions.append(Node(package='evlc_ros', executable='step_clock', name='step_clock',
                            output='screen',
                            parameters=[{'mode': mode, 'base_period_us': period}]))  # fmt: skip
    for n in ids:
        params = robot_params(backend, n, subs)
        common = params.get('/**', {}).get('ros__parameters', {})
        for node in ROBOT_NODES[backend]:
            own = params.get(f'{namespace(n)}/{node}', {}).get('ros__parameters', {})
            actions.append(Node(
                package='evlc_ros', executable=node, name=node, namespace=namespace(n),
                parameters=[{**common, **own}], output='screen', emulate_tty=True,
            ))  # fmt: skip
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('backend', default_value='hardware', description='hardware|sim'),
        DeclareLaunchArgument('robots', default_value='3'),
        DeclareLaunchArgument('robot_ids', default_value='', description='e.g. 2 or 1,3'),
        DeclareLaunchArgument('mode', default_value='event-vlc'),
        DeclareLaunchArgument('base_period_us', default_value='100'),
        DeclareLaunchArgument('seed', default_value='1000000'),
        DeclareLaunchArgument('episodes', default_value='20'),
        DeclareLaunchArgument('step_clock', default_value='true'),
        OpaqueFunction(function=_nodes),
    ])  # fmt: skip
