from glob import glob

from setuptools import find_packages, setup

package_name = "piano_score"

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
    description="Scores: MIDI I/O, note trajectories, fingering, repertoire and the score node.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "export = piano_score.export_cli:main",
            "inspect = piano_score.inspect_cli:main",
            "pieces = piano_score.pieces_cli:main",
            "score_node = piano_score.score_node:main",
        ],
    },
)
