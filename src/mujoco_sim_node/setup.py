from setuptools import find_packages, setup

package_name = "mujoco_sim_node"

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
    maintainer="BCI copilot maintainers",
    maintainer_email="maintainers@bci-copilot.org",
    description=("Franka Panda in MuJoCo driven by Pinocchio inverse kinematics, workspace mapping, trajectories, "
                 "rendering and the simulator node."),
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "mujoco_sim_node = mujoco_sim_node.mujoco_sim_node:main",
    ]},
)
