from setuptools import find_packages, setup

package_name = 'quad_flight_data'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    # Runtime dependencies are declared in package.xml (ROS convention) and pinned for the venv
    # in requirements.lock; setuptools must not fetch them on its own.
    install_requires=['setuptools'],
    extras_require={'test': ['pytest', 'scipy']},
    zip_safe=True,
    maintainer='quad_sosm developers',
    maintainer_email='quad-sosm@example.org',
    description=open('package.xml').read().split('<description>')[1].split('</description>')[0],
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'quad_recorder = quad_flight_data.bag_node:recorder_main',
            'quad_player = quad_flight_data.bag_node:player_main',
            'quadplot = quad_flight_data.cli:plot_main',
        ],
    },
)
