"""setuptools build of the parerr_ros ament_python package.

Works both under colcon (ament_python build type; setup.cfg moves the console
scripts to lib/parerr_ros so that `ros2 run parerr_ros parerr_node` finds them)
and with `pip install -e .` into the project venv (see Makefile: PEP 660
editable install, scripts land in .venv/bin).
"""

from glob import glob

from setuptools import find_packages, setup

package_name = "parerr_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # Built-in robot designs and the node's parameter file.
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml"))),
        ("share/" + package_name + "/config/robots", sorted(glob("config/robots/*.yaml"))),
    ],
    install_requires=["setuptools", "numpy", "scipy", "pyyaml", "mcap", "matplotlib"],
    zip_safe=True,
    maintainer="parerr team",
    maintainer_email="parerr@example.com",
    description="Accuracy analysis of planar parallel robots (ROS 2 node and CLI).",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "parerr = parerr_ros.cli:run",
            "parerr_node = parerr_ros.ros.entry:run",
        ],
    },
)
