"""Build script of the boost_converter_node ament_python package."""

import os

from setuptools import find_packages, setup

PACKAGE = "boost_converter_node"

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
    description="Electric damper, full-bridge rectifier, PWM boost converter and battery",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "boost_converter_node = boost_converter_node.start:main",
        ],
    },
)
