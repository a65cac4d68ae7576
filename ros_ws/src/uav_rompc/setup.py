"""Build script of the uav_rompc ament_python package (colcon, or pip install -e)."""

from setuptools import find_packages, setup

package_name = "uav_rompc"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["config/graph.yaml", "config/realtime.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="uav-rompc maintainers",
    maintainer_email="maintainers@uav-rompc.invalid",
    description="Estimator, MPC, controller and recorder nodes of uav-rompc (CFD-based ROMPC).",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "estimator = uav_rompc.estimator_node:main",
            "mpc = uav_rompc.mpc_node:main",
            "controller = uav_rompc.controller_node:main",
            "recorder = uav_rompc.recorder:main",
            "container = uav_rompc.container:main",
        ],
    },
)
