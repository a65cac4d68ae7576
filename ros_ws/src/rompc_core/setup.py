"""Build script of the rompc_core ament_python package (colcon, or pip install -e).

The runtime core of uav-rompc: plain Python on numpy, scipy and the QP solvers, no
rclpy and no CFD pipeline, reduction or synthesis code (the nonlinear plant's Euler
residual is here, rompc_core.euler; mesh generation, trim and linearisation are not).
The nodes and the offline pipeline both depend on it; it depends on neither.
"""

from setuptools import find_packages, setup

package_name = "rompc_core"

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
    description="Runtime core of uav-rompc: bundle, ROM estimator, MPC, control law, plant.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
)
