from setuptools import find_packages, setup

package_name = "decoder_node"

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
    description="The decoder node and its streaming core (causal ingestion, windows, inference on the checkpoint's network).",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "decoder_node = decoder_node.decoder_node:main",
    ]},
)
