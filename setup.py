"""Package layout: the top-level folders are subpackages of one ``granflow`` package.

``decks/`` installs as ``granflow.decks``, ``postproc/`` as ``granflow.postproc`` and so on,
so users import ``granflow.postproc``, never a bare ``postproc``. Static ``pyproject.toml``
cannot express "discover every package below each of these folders", so the list is made
here by discovery: a subpackage (or a data folder such as ``decks/templates/lammps``) added
under any of them is installed without editing a list. Everything else is in pyproject.toml.
"""

from setuptools import find_namespace_packages, setup

#: import name -> folder of the repository
ROOTS = {
    "granflow": "granflow",
    "granflow.decks": "decks",
    "granflow.postproc": "postproc",
    "granflow.validation": "validation",
    "granflow.wall_meshes": "wall_meshes",
    "granflow.sweeps": "sweeps",
}
_NOT_PACKAGES = ["*__pycache__*", "*.egg-info*"]


def _packages() -> list[str]:
    found = []
    for name, folder in ROOTS.items():
        found.append(name)
        found += [f"{name}.{sub}" for sub in find_namespace_packages(folder, exclude=_NOT_PACKAGES)]
    return found


setup(package_dir=ROOTS, packages=_packages())
