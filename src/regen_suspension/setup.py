"""Build script of the regen_suspension ament_python package."""

import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "regen_suspension"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        (os.path.join("share", PACKAGE), ["package.xml"]),
        (os.path.join("share", PACKAGE, "launch"), glob("launch/*.launch.py")),
        (os.path.join("share", PACKAGE, "config"), glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Regen suspension maintainers",
    maintainer_email="maintainers@regen-suspension.invalid",
    description="System package of the regenerative suspension simulator",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "simulate = regen_suspension.start:simulate",
            "summary = regen_suspension.start:summary",
            "study = regen_suspension.start:study",
            "record = regen_suspension.start:record",
            "replay = regen_suspension.start:replay",
            "rerun_bridge = regen_suspension.start:rerun_bridge",
            "benchmark = regen_suspension.start:benchmark",
        ],
    },
)
