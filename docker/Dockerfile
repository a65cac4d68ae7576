# uav-rompc in the very environment ./run.sh and ./test.sh build and CI tests: Debian 12,
# Python 3.11, and .venv with exactly the pinned versions (pyproject.toml,
# requirements-ros.txt: numpy 2.4.6, scipy, DAQP, HiGHS, mcap, and ROS 2 Jazzy's rclpy
# 7.1.6 and common interfaces 5.3.6 as wheels). No apt ROS: its message packages are
# compiled against Ubuntu's numpy 1.26, which would mean other versions than the tested
# ones (docker/README.md, "On a ROS installation", for colcon in a ROS workspace).
#
# Build from the repository root:   docker build -f docker/Dockerfile -t uav-rompc .
# See docker/README.md for running it.
FROM python:3.11.7-slim-bookworm

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1

# libstdc++ and libgomp for the ROS 2 and solver wheels; git for the Monte Carlo
# records' commit field (everything else comes from the package registry, pinned)
RUN apt-get update \
    && apt-get install -y --no-install-recommends libstdc++6 libgomp1 git \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/uav-rompc
COPY pyproject.toml README.md requirements-ros.txt run.sh test.sh ./
COPY scripts ./scripts
COPY offline ./offline
COPY ros_ws ./ros_ws
COPY bench ./bench
COPY configs ./configs
COPY tests ./tests
COPY docs ./docs
# the same installation as on a fresh machine: .venv with the pins, the four ROS packages
# editable, the nodes' console scripts; fails if one is missing
RUN bash scripts/setup_env.sh \
    && for exe in plant estimator mpc controller recorder container hostile_traffic; do \
        test -x ".venv/bin/$exe" || { echo "missing .venv/bin/$exe" >&2; exit 1; }; \
    done \
    && .venv/bin/python -c "import numpy, rclpy; print('numpy', numpy.__version__)"

COPY docker/entrypoint.sh /uav_rompc_entrypoint.sh
RUN chmod +x /uav_rompc_entrypoint.sh
ENTRYPOINT ["/uav_rompc_entrypoint.sh"]
CMD ["bash"]
