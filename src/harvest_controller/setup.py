"""Build script of the harvest_controller ament_python package."""

import os

from setuptools import find_packages, setup

PACKAGE = "harvest_controller"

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
    description="Chooses the suspension mode from roughness, state of charge and preference",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "harvest_controller = harvest_controller.start:main",
        ],
    },
)
