from setuptools import find_packages, setup

package_name = 'quad_batch'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    # Runtime dependencies are declared in package.xml (ROS convention) and pinned for the venv
    # in requirements.lock / requirements-dask.lock; setuptools must not fetch them on its own.
    install_requires=['setuptools'],
    # The distributed engine of `quadfly gains certify --scheduler` (pinned in requirements-dask.lock).
    extras_require={'dask': ['distributed'], 'test': ['pytest']},
    zip_safe=False,
    maintainer='quad_sosm developers',
    maintainer_email='quad-sosm@example.org',
    description=open('package.xml').read().split('<description>')[1].split('</description>')[0],
    license='Apache-2.0',
)
