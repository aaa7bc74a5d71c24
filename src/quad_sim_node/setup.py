import glob
import os

from setuptools import find_packages, setup

package_name = 'quad_sim_node'
# The onboard stage firmware (top-level firmware/pwm_stage) runs inside the simulator: installed with the
# package into share/quad_sim_node/firmware/pwm_stage, where quad_sim_node.pwm_stage finds it.
_here = os.path.dirname(os.path.abspath(__file__))
firmware = sorted(os.path.relpath(f, _here) for f in glob.glob(os.path.join(_here, '..', '..', 'firmware', 'pwm_stage', '*.py')))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ] + ([('share/' + package_name + '/firmware/pwm_stage', firmware)] if firmware else []),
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
            'quad_sim = quad_sim_node.sim_node:main',
        ],
    },
)
