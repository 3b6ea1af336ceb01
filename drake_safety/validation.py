"""What every config's validation shares: the error and the checks that build its message.

Each config dataclass validates its own fields (a ``Validate(where, path)`` method next to
it: perception/config.py, planning/config.py, safety_config.py, ...), one rule per field,
and scenario.py composes them. ``where`` is the file (or "<data>", or the system that checks
a config it was handed); ``path`` is the config's place in the scenario ("perception",
"perception.cameras[0]"), so every message reads ``FILE: FIELD.PATH must be ...``.
"""

from __future__ import annotations

import math


class ScenarioError(ValueError):
    """A scenario that cannot be loaded or is impossible; the message names file and field."""


def require(cond: bool, where: str, name: str, message: str):
    """Raise ``ScenarioError("WHERE: NAME MESSAGE")`` unless ``cond``."""
    if not cond:
        raise ScenarioError(f"{where}: {name} {message}")


def finite(values) -> bool:
    """Whether every value is a finite int or float (bools are ints: the types check those)."""
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


def join(path: str, name: str) -> str:
    """``path.name`` (or ``name`` for the top level)."""
    return f"{path}.{name}" if path else name
