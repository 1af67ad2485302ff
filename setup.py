"""ament_python package rgpc_ros (``colcon build`` on Jazzy, or ``pip install -e .``)."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'rgpc_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.json')),
    ],
    install_requires=['setuptools'],
    # live_view_node / RGPC_LOOP_LIVE / demo --live: pip install "rgpc_ros[live]"
    extras_require={'live': ['websockets>=13']},
    zip_safe=True,
    maintainer='rgpc_ros developers',
    maintainer_email='dev@rgpc.invalid',
    description='Robustified GPC via Youla/H-infinity for a hydraulic actuator, on ROS 2',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'rgpc = rgpc_ros.cli:main_exit',
            'plant_node = rgpc_ros.nodes.plant:main',
            'disturbance_node = rgpc_ros.nodes.disturbance:main',
            'design_server = rgpc_ros.nodes.design_server:main',
            'controller_node = rgpc_ros.nodes.controller:main',
            'recorder_node = rgpc_ros.nodes.recorder:main',
            'player_node = rgpc_ros.nodes.player:main',
            'rgpc_loop = rgpc_ros.nodes.loop:main',
            'excitation_node = rgpc_ros.nodes.excitation:main',
            'live_view_node = rgpc_ros.nodes.live_view:main',
        ],
    },
)
