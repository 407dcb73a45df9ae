from setuptools import find_packages, setup

package_name = "bci_tools"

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
    description="Tools for the graph's topics: topic list/echo/hz, a capturing subscriber, the MCAP recorder, "
                "the Foxglove live view.",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "live_view_node = bci_tools.live_view_node:main",
        "mcap_recorder_node = bci_tools.mcap_recorder_node:main",
    ]},
)
