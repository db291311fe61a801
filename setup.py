"""Package layout that pyproject.toml cannot express on its own.

``config/`` (airframes, scenarios, example missions) is the one editable copy of the shipped
YAML; it is installed as the package ``autopilot.data`` so that an installed wheel reads it
with :mod:`importlib.resources` (see :func:`autopilot.config.packaged_path`). Everything else
is in pyproject.toml.
"""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["autopilot*", "sitl_plant*"]) + ["autopilot.data"],
    package_dir={"autopilot.data": "config"},
)
