from glob import glob

from setuptools import find_packages, setup

package_name = 'flexlink_plant'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        # RViz: the link and the wall of beam_marker in frame world (rviz2 -d ...)
        ('share/' + package_name + '/rviz', glob('rviz/*.rviz')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='flexlink maintainers',
    maintainer_email='maintainers@flexlink.dev',
    description='Exact simulation of a one-link flexible arm against a wall, as a ROS 2 node',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_node = flexlink_plant.nodes.plant_node:main',
        ],
    },
)
