"""Where the package's data files live: robot models and scenario diagrams.

The top-level folders ``models/`` and ``diagrams/`` ship inside the package as
``drake_safety.models`` and ``drake_safety.diagrams`` (see pyproject.toml), so these functions work
from an editable install and from a regular ``pip install .`` alike.

Robot models are addressed by ``package://drake_safety/<file>`` URLs; call
:func:`AddDrakeSafetyPackage` on a parser (or its package map) before loading them::

    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    parser.AddModels(url="package://drake_safety/planar_3dof.sdf")

This module imports no Drake code; it only duck-types Drake's ``Parser`` / ``PackageMap``.
"""

from __future__ import annotations

import importlib.resources
import os
import pathlib

#: The ROS package name under which models/ is registered (models/package.xml).
PACKAGE_NAME = "drake_safety"

#: URL prefix of files in models/.
PACKAGE_URL_PREFIX = f"package://{PACKAGE_NAME}/"


def _package_dir(package: str) -> pathlib.Path:
    traversable = importlib.resources.files(package)
    try:
        path = pathlib.Path(os.fspath(traversable))
    except TypeError as e:  # e.g. a zip import: the data is not on the file system
        raise RuntimeError(
            f"drake_safety: the data package {package!r} is not a directory on the file system "
            f"({traversable!r}); install drake_safety unzipped"
        ) from e
    if not path.is_dir():
        raise RuntimeError(f"drake_safety: the data package {package!r} is not at {path}")
    return path


def models_dir() -> pathlib.Path:
    """Returns the folder holding the robot models (``package://drake_safety/`` maps to it)."""
    return _package_dir("drake_safety.models")


def diagrams_dir() -> pathlib.Path:
    """Returns the folder holding the built-in scenario YAML files."""
    return _package_dir("drake_safety.diagrams")


def AddDrakeSafetyPackage(package_map_or_parser) -> None:
    """Registers the package ``drake_safety`` -> :func:`models_dir` with Drake.

    Does nothing when the package map already knows ``drake_safety`` (whatever path it holds), so
    it is safe to call more than once.

    Args:
        package_map_or_parser: A ``pydrake.multibody.parsing.PackageMap`` or a ``Parser`` (its
            ``package_map()`` is used).

    Raises:
        TypeError: If the argument is neither.
    """
    package_map = package_map_or_parser
    if callable(getattr(package_map, "package_map", None)):
        package_map = package_map.package_map()
    if not (hasattr(package_map, "Contains") and hasattr(package_map, "Add")):
        raise TypeError(
            "AddDrakeSafetyPackage: expected a pydrake PackageMap or Parser, got "
            f"{type(package_map_or_parser).__name__}"
        )
    if not package_map.Contains(PACKAGE_NAME):
        package_map.Add(PACKAGE_NAME, str(models_dir()))


def resolve_package_url(url_or_path: str | os.PathLike) -> pathlib.Path:
    """Maps ``package://drake_safety/<rel>`` to ``models_dir() / <rel>``; other input as a path.

    Args:
        url_or_path: A ``package://drake_safety/...`` URL or a file-system path.

    Returns:
        The file-system path (not checked for existence).

    Raises:
        ValueError: For a ``package://`` URL of another package, or one without a file.
    """
    text = os.fspath(url_or_path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if text.startswith(PACKAGE_URL_PREFIX):
        relative = text[len(PACKAGE_URL_PREFIX):]
        if not relative:
            raise ValueError(f"{text!r}: the URL names no file")
        return models_dir() / relative
    if text.startswith("package://"):
        raise ValueError(
            f"{text!r}: only package://{PACKAGE_NAME}/... URLs can be resolved without Drake's "
            "PackageMap"
        )
    return pathlib.Path(text)


def available_scenarios() -> list[str]:
    """Returns the names (file stems) of the built-in scenarios in :func:`diagrams_dir`, sorted."""
    return sorted(p.stem for p in diagrams_dir().glob("*.yaml") if p.is_file())


def resolve_scenario_path(name_or_path: str | os.PathLike) -> pathlib.Path:
    """Finds a scenario file.

    Args:
        name_or_path: A path to an existing file (returned as is), or the name of a built-in
            scenario such as ``planar_clear`` or ``planar_clear.yaml`` (looked up in
            :func:`diagrams_dir`).

    Returns:
        The path of the scenario file.

    Raises:
        FileNotFoundError: If neither exists; the message lists the built-in scenarios.
    """
    path = pathlib.Path(name_or_path)
    if path.is_file():
        return path
    name = path.name
    if len(path.parts) == 1 and name not in ("", ".", ".."):
        candidate = diagrams_dir() / (name if path.suffix == ".yaml" else f"{name}.yaml")
        if candidate.is_file():
            return candidate
    available = available_scenarios()
    listing = ", ".join(available) if available else "(none)"
    raise FileNotFoundError(
        f"scenario {os.fspath(name_or_path)!r} is neither an existing file nor a built-in "
        "scenario; "
        f"built-in scenarios in {diagrams_dir()}: {listing}"
    )
