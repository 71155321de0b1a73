"""Build script of the road_profile_node ament_python package."""

import os

from setuptools import find_packages, setup

PACKAGE = "road_profile_node"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        (os.path.join("share", PACKAGE), ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Regen suspension maintainers",
    maintainer_email="maintainers@regen-suspension.invalid",
    description="ISO 8608 random road profiles published as the elevation under the wheel",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "road_profile_node = road_profile_node.start:main",
        ],
    },
)
