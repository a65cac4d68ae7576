# uav-rompc on a stock ROS 2 Jazzy image (Ubuntu 24.04, Python 3.12).
#
# Build from the repository root:   docker build -f docker/Dockerfile -t uav-rompc .
# See docker/README.md for running it.
FROM ros:jazzy

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1

# Python dependencies from Ubuntu, not from PyPI: ROS's message packages are compiled
# against Ubuntu's numpy (1.26), and a pip numpy 2 would break them. rclpy and the
# common_interfaces messages (std_msgs, geometry_msgs, nav_msgs, diagnostic_msgs,
# rosgraph_msgs) are part of the image already.
RUN apt-get update \
    && apt-get install -y --no-install-recommends \
        python3-pip \
        python3-numpy \
        python3-scipy \
        python3-matplotlib \
        python3-yaml \
        python3-tqdm \
        python3-lz4 \
        python3-zstandard \
        python3-pytest \
        python3-pytest-timeout \
    && rm -rf /var/lib/apt/lists/*

# The MCAP libraries, the QP solver and the HiGHS LP solver have no Ubuntu package (or
# not at our versions): pinned from PyPI, next to the system Python (their numpy/scipy
# requirements are met by Ubuntu's, so pip leaves those alone).
RUN pip3 install --break-system-packages mcap==1.6.0 mcap-ros2-support==0.6.0 \
        osqp==1.1.3 daqp==0.11.0 highspy==1.16.0

# The offline pipeline (CFD, reduction, synthesis, reports); it imports the runtime core
# rompc_core, which colcon builds below with the ROS packages. --no-deps keeps the apt
# numpy/scipy/matplotlib instead of the versions pinned in pyproject.toml.
WORKDIR /opt/uav-rompc
COPY pyproject.toml README.md ./
COPY offline ./offline
COPY tests ./tests
RUN pip3 install --break-system-packages --no-deps .
# The run script of the node graph; on this image it starts each node with `ros2 run`.
COPY scripts/run_graph.sh ./scripts/run_graph.sh

# The four ament_python packages (the runtime core and the nodes), built with colcon.
WORKDIR /ws
COPY ros_ws/src ./src
RUN source /opt/ros/jazzy/setup.bash \
    && apt-get update \
    && rosdep update --rosdistro jazzy \
    && rosdep install --from-paths src --ignore-src --rosdistro jazzy -y \
    && rm -rf /var/lib/apt/lists/* \
    && colcon build --symlink-install --packages-select rompc_core msgs_util fom_sim uav_rompc \
    && for exe in fom_sim/lib/fom_sim/plant uav_rompc/lib/uav_rompc/estimator \
        uav_rompc/lib/uav_rompc/mpc uav_rompc/lib/uav_rompc/controller \
        uav_rompc/lib/uav_rompc/recorder uav_rompc/lib/uav_rompc/container \
        msgs_util/lib/msgs_util/hostile_traffic; do \
        test -x "install/$exe" || { echo "missing install/$exe (setup.cfg script_dir?)" >&2; exit 1; }; \
    done

ENV RMW_IMPLEMENTATION=rmw_fastrtps_cpp
COPY docker/entrypoint.sh /uav_rompc_entrypoint.sh
RUN chmod +x /uav_rompc_entrypoint.sh
ENTRYPOINT ["/uav_rompc_entrypoint.sh"]
CMD ["bash"]
