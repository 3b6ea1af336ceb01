"""The YAML plumbing of scenario files: parsing, tags, ``--set`` overrides, key checks,
deprecated keys, and the typed load (Drake's ``yaml_load_typed``).

Nothing here knows a scenario's fields: scenario.py passes its schema (the ``Scenario``
dataclass) and its renamed keys, and validates the result.
"""

import dataclasses
import re
import typing
import warnings

import yaml
from pydrake.common.yaml import yaml_load_typed

from drake_safety.validation import ScenarioError


class ScenarioDeprecationWarning(DeprecationWarning):
    """A scenario file (or override) that uses a key under its old name."""


# Python hides a DeprecationWarning raised outside __main__; this one is about the user's file,
# not about code, so it is shown (on stderr, once per file and key) unless a filter says else.
warnings.filterwarnings("default", category=ScenarioDeprecationWarning)


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 floats: ``1e-3`` is a number, not a string.

    Tagged mappings (``!Rpy {deg: [...]}`` in model directives) are kept as :class:`_Tagged`
    and written back with their tag, so ``yaml_load_typed`` sees them as Drake documents them.
    """


class _Tagged:
    def __init__(self, tag, value):
        self.tag, self.value = tag, value


class _Dumper(yaml.SafeDumper):
    pass


def _construct_tagged(loader, tag_suffix, node):
    if isinstance(node, yaml.MappingNode):
        return _Tagged("!" + tag_suffix, loader.construct_mapping(node, deep=True))
    if isinstance(node, yaml.SequenceNode):
        return _Tagged("!" + tag_suffix, loader.construct_sequence(node, deep=True))
    return _Tagged("!" + tag_suffix, loader.construct_scalar(node))


def _represent_tagged(dumper, tagged):
    if isinstance(tagged.value, dict):
        return dumper.represent_mapping(tagged.tag, tagged.value)
    if isinstance(tagged.value, list):
        return dumper.represent_sequence(tagged.tag, tagged.value)
    return dumper.represent_scalar(tagged.tag, str(tagged.value))


_Loader.add_multi_constructor("!", _construct_tagged)
_Dumper.add_representer(_Tagged, _represent_tagged)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def yaml_load(text):
    """YAML text -> plain Python data (tags kept for ``LoadTyped``)."""
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


def ReadMapping(text: str, where: str) -> dict:
    """The top-level mapping of a YAML document; ScenarioError if malformed or empty."""
    try:
        raw = yaml_load(text)
    except (yaml.YAMLError, ValueError) as e:
        raise ScenarioError(f"{where}: malformed YAML: {e}") from None
    if raw is None:  # an empty file would silently run every default
        raise ScenarioError(f"{where}: the scenario is empty; state at least its name "
                            "(every other field has a default)")
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: a scenario must be a mapping of sections, got "
                            f"{type(raw).__name__}")
    return raw


# ----------------------------------------------------------------------------- deprecated keys


def _deprecated(where: str, old: str, new: str, what: str = ""):
    warnings.warn(f"{where}: {what}the key '{old}' is deprecated: it is '{new}' now (rename it; "
                  f"the old key will stop working)", ScenarioDeprecationWarning, stacklevel=4)


def RenameDeprecatedKeys(raw: dict, renamed: dict[str, str], where: str):
    """Top-level keys under an old name (``renamed``: old -> new) are moved to the new one,
    each with a ``ScenarioDeprecationWarning`` naming the file; both names is an error."""
    for old, new in renamed.items():
        if old not in raw:
            continue
        if new in raw:
            raise ScenarioError(f"{where}: both '{old}' (deprecated) and '{new}' are given: "
                                f"keep '{new}'")
        _deprecated(where, old, new)
        raw[new] = raw.pop(old)


def RenameDeprecatedOverride(assignment: str, renamed: dict[str, str], where: str) -> str:
    """``old.rest=value`` -> ``new.rest=value`` (with the warning) for a renamed first key."""
    key, sep, value = assignment.partition("=")
    head, dot, rest = key.strip().partition(".")
    if sep and head in renamed:
        _deprecated(where, head, renamed[head], f"override '{assignment}': ")
        return f"{renamed[head]}{dot}{rest}={value}"
    return assignment


# ------------------------------------------------------------------------------- key checking


def _struct_fields(tp) -> dict | None:
    """The field types of a dataclass or of a Drake struct with ``__fields__``
    (``DrakeLcmParams``), else None."""
    if dataclasses.is_dataclass(tp):
        return typing.get_type_hints(tp)
    fields = getattr(tp, "__fields__", None)
    if isinstance(fields, tuple) and all(hasattr(f, "name") and hasattr(f, "type")
                                         for f in fields):
        return {f.name: f.type for f in fields}
    return None


def _dataclass_of(tp):
    """(the struct type inside tp, its container: None | "list" | "dict"), or (None, None).

    Lists of dataclasses and maps of name -> dataclass or Drake struct are checked key by key;
    other Drake types (``ModelDirective``) are left to ``yaml_load_typed``."""
    if dataclasses.is_dataclass(tp):
        return tp, None
    origin = typing.get_origin(tp)
    if origin is list:
        (arg,) = typing.get_args(tp)
        if dataclasses.is_dataclass(arg):
            return arg, "list"
    if origin is dict:
        key, arg = typing.get_args(tp)
        if key is str and _struct_fields(arg) is not None:
            return arg, "dict"
    return None, None


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_scalar(value, tp, path, where):
    """Type errors named with the field (yaml_load_typed's own messages do not name it)."""
    args = typing.get_args(tp)
    if type(None) in args:
        if value is None:
            return
        (tp,) = [a for a in args if a is not type(None)]
    origin = typing.get_origin(tp)
    if origin is list:
        if not isinstance(value, list):
            raise ScenarioError(f"{where}: '{path}' must be a list, got {value!r}")
        (item,) = typing.get_args(tp)
        for k, v in enumerate(value):
            _check_scalar(v, item, f"{path}[{k}]", where)
        return
    ok = {
        float: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
        int: lambda v: isinstance(v, int) and not isinstance(v, bool),
        bool: lambda v: isinstance(v, bool),
        str: lambda v: isinstance(v, str),
    }.get(tp)
    if ok is not None and not ok(value):
        raise ScenarioError(f"{where}: '{path}' must be {_type_name(tp)}, got {value!r}")


def CheckKeys(data, schema, path: str, where: str):
    """Unknown keys are errors, named with their full dotted path; so are scalars of the
    wrong type."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{where}: '{path or '<top>'}' must be a mapping, got {data!r}")
    hints = _struct_fields(schema)
    for key, value in data.items():
        full = f"{path}.{key}" if path else str(key)
        if key not in hints:
            known = ", ".join(sorted(hints))
            raise ScenarioError(f"{where}: unknown key '{full}' (known here: {known})")
        sub, container = _dataclass_of(hints[key])
        if sub is None:
            _check_scalar(value, hints[key], full, where)
        elif container == "list":
            if not isinstance(value, list):
                raise ScenarioError(f"{where}: '{full}' must be a list, got {value!r}")
            for k, item in enumerate(value):
                CheckKeys(item, sub, f"{full}[{k}]", where)
        elif container == "dict":
            if not isinstance(value, dict):
                raise ScenarioError(f"{where}: '{full}' must be a mapping, got {value!r}")
            for name, item in value.items():
                CheckKeys(item, sub, f"{full}.{name}", where)
        else:
            CheckKeys(value, sub, full, where)


# ---------------------------------------------------------------------------------- overrides


def _apply_override(data: dict, assignment: str, where: str):
    if "=" not in assignment:
        raise ScenarioError(f"{where}: override '{assignment}' is not of the form "
                            "key.path=value")
    key, text = assignment.split("=", 1)
    try:
        value = yaml_load(text)
    except (yaml.YAMLError, ValueError) as e:
        raise ScenarioError(f"{where}: override '{assignment}': bad value: {e}") from None
    node = data
    parts = key.strip().split(".")
    for part in parts[:-1]:
        if isinstance(node, list):
            node = node[int(part)]
        else:
            node = node.setdefault(part, {})
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


def ApplyOverrides(raw: dict, overrides, where: str, renamed: dict[str, str] | None = None):
    """``"key.path=value"`` strings (values parsed as YAML; list items by index, e.g.
    ``obstacles.0.radius=0.25``) applied to the raw mapping, in order. A first key under its
    old name (``renamed``: old -> new) is renamed, with a ``ScenarioDeprecationWarning``."""
    for assignment in overrides:
        try:
            _apply_override(raw, RenameDeprecatedOverride(assignment, renamed or {}, where),
                            where)
        except (IndexError, ValueError, TypeError, AttributeError) as e:
            if isinstance(e, ScenarioError):
                raise
            raise ScenarioError(f"{where}: override '{assignment}': {e}") from None


def LoadTyped(schema, raw: dict, where: str):
    """``yaml_load_typed`` of the raw mapping (its errors as ScenarioError naming ``where``)."""
    try:
        return yaml_load_typed(schema=schema, data=yaml.dump(raw, Dumper=_Dumper))
    except (RuntimeError, TypeError, ValueError) as e:
        raise ScenarioError(f"{where}: {e}") from None
