from setuptools import find_packages, setup

package_name = "copilot_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["knowledge_graph.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="BCI copilot maintainers",
    maintainer_email="maintainers@bci-copilot.org",
    description="Second-thought copilot: motion-state classifier, critic, knowledge graph, state machine and the copilot node.",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "copilot_node = copilot_node.copilot_node:main",
    ]},
)
