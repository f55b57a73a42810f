"""ament_python package evlc_ros: `colcon build` on a robot, `pip install -e .` in the venv."""

import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'evlc_ros'

# One console script per ROS node (`ros2 run evlc_ros <node>`) and per command-line tool.
NODES: list[str] = [
    'container = evlc_ros.nodes.container:main',
    'decoder = evlc_ros.nodes.decoder:main',
    'event_publisher = evlc_ros.nodes.event_publisher:main',
    'integration_msg_node = evlc_ros.nodes.integration_msg_node:main',
    'landmark = evlc_ros.nodes.landmark:main',
    'led_communication_node = evlc_ros.nodes.led_communication_node:main',
    'policy_swap = evlc_ros.nodes.policy_swap:main',
    'policypi = evlc_ros.nodes.policypi:main',
    'replay = evlc_ros.nodes.replay:main',
    'step_clock = evlc_ros.nodes.step_clock:main',
    'turntable = evlc_ros.nodes.turntable:main',
    'usb_cam = evlc_ros.nodes.usb_cam:main',
    'world = evlc_ros.nodes.world:main',
]
TOOLS: list[str] = [
    'evlc-bringup = evlc_ros.cli.bringup:main',
    'evlc-decode = evlc_ros.cli.decode:main',
    'evlc-demo = evlc_ros.cli.demo:main',
    'evlc-encode = evlc_ros.cli.encode:main',
    'evlc-events = evlc_ros.cli.events:main',
    'evlc-record = evlc_ros.cli.record:main',
    'evlc-train = evlc_ros.learn.train:main',
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, f'{PACKAGE}.*']),
    package_data={PACKAGE: ['py.typed', 'link/*.json']},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/launch', glob('launch/*.py')),
        (f'share/{PACKAGE}/config', glob('config/*.yaml')),
        (f'share/{PACKAGE}/config/bringup', glob('config/bringup/*.yaml')),
        (f'share/{PACKAGE}/config/robots', glob('config/robots/*.yaml')),
        (f'share/{PACKAGE}/config/train', glob('config/train/*.yaml')),
        (f'share/{PACKAGE}/config/dds', glob('config/dds/*.xml')),  # Fast DDS profiles
        (f'share/{PACKAGE}/policies', [p for p in glob('policies/*') if os.path.isfile(p)]),
        (f'share/{PACKAGE}/policies/ablations', glob('policies/ablations/*')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='evlc_ros maintainers',
    maintainer_email='maintainers@evlc-ros.dev',
    description='Event-camera visible light communication for look-alike robots on ROS 2.',
    license='Apache-2.0',
    python_requires='>=3.11',
    entry_points={'console_scripts': NODES + TOOLS},
)
