# The same graph on the official ROS 2 Jazzy image: ROS from /opt/ros/jazzy, everything else pinned
# exactly as on a laptop, installed and built by the same scripts/setup.sh.
#
#   docker build -f docker/Dockerfile -t bci-copilot .
#   docker run --rm -it bci-copilot                                # the main job on the stand-in
#   docker run --rm -it bci-copilot bash -lc 'python run_pipeline.py --speed 1 & sleep 60; \
#        ros2 topic echo /decoder/midpoint'                        # the real ros2 CLI on the topics
#   (add --cap-add=SYS_NICE for the nodes' real-time scheduling at 1x; without it they run time-shared)
FROM ros:jazzy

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
CMD ["bash", "-lc", "source scripts/env.sh && python run_pipeline.py --speed 2"]
