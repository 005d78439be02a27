"""The package list, derived from the folders so that no module can be left out of a wheel.

``master/`` installs as ``vrtcosim`` and ``fmus/`` as ``vrtcosim_fmus``; every sub-package below
them is found, not typed.  Everything else is declared in pyproject.toml.
"""
from setuptools import find_packages, setup

ROOTS = {"vrtcosim": "master", "vrtcosim_fmus": "fmus"}


def packages():
    out = []
    for name, folder in ROOTS.items():
        out.append(name)
        out += [f"{name}.{p}" for p in find_packages(folder)]
    return out


setup(packages=packages(), package_dir=dict(ROOTS))
