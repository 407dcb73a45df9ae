from setuptools import find_packages, setup

package_name = "eeg_source_node"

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
    description="Replay node (WAY-EEG-GAL or a lab's own XDF, EDF, BDF, BrainVision or FIF file) and Lab "
                "Streaming Layer acquisition node.",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "replay_node = eeg_source_node.replay_node:main",
        "lsl_source_node = eeg_source_node.lsl_source_node:main",
    ]},
)
