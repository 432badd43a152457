from setuptools import find_packages, setup

package_name = 'flexlink_msgs_py'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='flexlink maintainers',
    maintainer_email='maintainers@flexlink.dev',
    description='flexlink topic contract, parameter specs, bag recording, replay and repair',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'bag_recorder = flexlink_msgs_py.nodes.recorder_node:main',
            'bag_player = flexlink_msgs_py.nodes.player_node:main',
            'foxglove_server = flexlink_msgs_py.nodes.foxglove_node:main',
        ],
    },
)
