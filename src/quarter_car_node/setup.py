"""Build script of the quarter_car_node ament_python package."""

import os

from setuptools import find_packages, setup

PACKAGE = "quarter_car_node"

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
    description="Two-degree-of-freedom quarter car",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "quarter_car_node = quarter_car_node.start:main",
        ],
    },
)
