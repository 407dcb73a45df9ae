from setuptools import find_packages, setup

package_name = "bci_learning"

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
    description="ROS-free learning stack: the decoder networks and ridge, training, checkpoints and their inference runtime, metrics and timing baselines, experiments, the Ray grid and result tables.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
