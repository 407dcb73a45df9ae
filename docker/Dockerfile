# The same graph on the official ROS 2 Jazzy image: ROS from /opt/ros/jazzy (its apt repository, with
# ros2cli and ros2bag), everything else pinned exactly as on a laptop, installed and built by the same
# scripts/setup.sh. Needs the ROS image and apt repository and PyPI; without them see
# docker/Dockerfile.wheelhouse (ROS from its PyPI wheels, every package from a wheelhouse).
#
#   docker build -f docker/Dockerfile -t bci-copilot .       # --build-arg BASE=<another ROS 2 Jazzy image>
#   docker run --rm -v "$PWD/runs:/opt/bci-copilot/runs" bci-copilot      # the main job on the stand-in
#   docker run --rm -it bci-copilot bash -c 'source scripts/env.sh; python run_pipeline.py --domain-id 7 \
#        --duration 60 & sleep 30; ROS_DOMAIN_ID=7 ros2 topic echo /decoder/midpoint'   # the real ros2 CLI
#   (add --cap-add=SYS_NICE for the nodes' real-time scheduling at 1x; without it they run time-shared)
ARG BASE=ros:jazzy
FROM ${BASE}

ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
ENV DEBIAN_FRONTEND=noninteractive \
    BCI_SYSTEM_ROS=1 \
    BCI_PYTHON=python3 \
    BCI_VENV=/opt/bci-venv \
    BCI_CACHE_DIR=/var/cache/bci_copilot \
    MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-venv python3-pip python3-dev libosmesa6 git \
        ros-jazzy-rclpy ros-jazzy-common-interfaces ros-jazzy-rosidl-default-generators \
        ros-jazzy-ros2topic ros-jazzy-ros2bag ros-jazzy-rosbag2-storage-mcap python3-colcon-common-extensions \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/bci-copilot
COPY requirements.txt constraints.txt ./
COPY scripts/ scripts/
# torch's CPU build comes from its own index (PyPI's default build is the multi-GB CUDA one)
ENV BCI_PIP_ARGS="--extra-index-url ${TORCH_INDEX_URL}"
COPY . .
RUN bash scripts/setup.sh && bash -lc 'source scripts/env.sh && python run_pipeline.py --prepare-only'

RUN printf 'source /opt/bci-copilot/scripts/env.sh\n' >> /root/.bashrc
# the README's main job; the report lands in /opt/bci-copilot/runs/latest (mount a volume there)
CMD ["bash", "scripts/run.sh"]
