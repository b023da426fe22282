"""Build script of the ground_height_corrector ament_python package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'ground_height_corrector'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))
         + sorted(glob('config/*.json'))),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    python_requires='>=3.10',
    install_requires=[
        'numpy>=1.26',
        'numba>=0.59',
        'pyyaml>=6.0',
        'scipy>=1.11',
    ],
    extras_require={
        'validation': ['mujoco>=3.0'],
        'plots': ['matplotlib>=3.7'],
    },
    tests_require=['pytest'],
    zip_safe=False,
    maintainer='ground_height_corrector developers',
    maintainer_email='maintainers@users.noreply.example',
    description=(
        'Ground-height correction for biped walking over imperfectly perceived '
        'terrain, with a ROS 2 node.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'ground_height_corrector_node = ground_height_corrector.node:main',
            'ground-height-corrector = ground_height_corrector.cli:main',
        ],
    },
)
