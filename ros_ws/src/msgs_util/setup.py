"""Build script of the msgs_util ament_python package (colcon, or pip install -e)."""

from setuptools import find_packages, setup

package_name = "msgs_util"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="uav-rompc maintainers",
    maintainer_email="maintainers@uav-rompc.invalid",
    description="Topic names, QoS profiles and message conversion for the uav-rompc nodes.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "hostile_traffic = msgs_util.hostile:main",
        ],
    },
)
