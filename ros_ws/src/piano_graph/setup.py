from glob import glob

from setuptools import find_packages, setup

package_name = "piano_graph"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pianist developers",
    maintainer_email="pianist@example.org",
    description="The graph's plumbing: topics, QoS, message and parameter conversions, launching.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "launch = piano_graph.launch_cli:main",
        ],
    },
)
