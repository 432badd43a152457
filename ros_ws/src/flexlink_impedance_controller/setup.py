from glob import glob

from setuptools import find_packages, setup

package_name = 'flexlink_impedance_controller'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        # scenarios/ is a symbolic link to the repository's scenarios/ (followed by the copy)
        ('share/' + package_name + '/scenarios', glob('scenarios/*.yaml')),
        # the Foxglove layout of flexlink watch --foxglove and flexlink bag serve
        ('share/' + package_name + '/foxglove', glob('foxglove/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='flexlink maintainers',
    maintainer_email='maintainers@flexlink.dev',
    description=('Sliding-mode impedance controller, scenarios, batch engine and analysis '
                 'for flexlink'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller_node = flexlink_impedance_controller.nodes.controller_node:main',
            'scenario_node = flexlink_impedance_controller.nodes.scenario_node:main',
            'flexlink = flexlink_impedance_controller.cli.main:main',
        ],
    },
)
