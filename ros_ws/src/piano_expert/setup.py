from setuptools import find_packages, setup

package_name = "piano_expert"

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
    maintainer="pianist developers",
    maintainer_email="pianist@example.org",
    description="The scripted pianist: planning, IK acting, forearm search and expert_node.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "demonstrate = piano_expert.demonstrate:main",
            "expert_node = piano_expert.expert_node:main",
        ],
    },
)
