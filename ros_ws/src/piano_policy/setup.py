from glob import glob

from setuptools import find_packages, setup

package_name = "piano_policy"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["data/*", "data/**/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pianist developers",
    maintainer_email="pianist@example.org",
    description="RNN-MLP DroQ in torch: networks, trainer, learner and policy nodes.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "assess = piano_policy.assess:main",
            "distill = piano_policy.distill:main",
            "learner_node = piano_policy.learner_node:main",
            "plot = piano_policy.plot:main",
            "policy_node = piano_policy.policy_node:main",
            "report = piano_policy.report:main",
            "shipped = piano_policy.shipped:main",
            "sweep = piano_policy.sweep:main",
            "train = piano_policy.train:main",
        ],
    },
)
