"""Checks raw YAML against a config dataclass before Drake's ``yaml_load_typed`` reads it.

``yaml_load_typed`` reports a bad value as e.g. ``could not convert string to
float: 'abc'``, without saying which field. :func:`check_yaml` walks the raw YAML
mapping against the schema's type hints first and raises a ``ValueError`` that
names the field by its dotted path, the type expected and the value found::

    scenario field 'tracker.period': expected a number, got 'fast'
    scenario field 'reach_start_offset[1]': expected a number, got 'a'
    scenario: unknown field 'operator.stifness' (did you mean 'stiffness'? known: ...)
    scene field 'stitch.c' is missing: a stitch needs p_i, p_e and c

It accepts exactly what ``yaml_load_typed`` accepts (an int for a float, an
integral float for an int, numeric strings such as an unquoted ``1e-3``, and the
strings ``true``/``false`` for a bool), except NaN, which no field takes. Ranges
(positive radius, periods that are multiples of the plant step, ...) are the
``validate()`` methods' job.

Types understood: ``float``, ``int``, ``bool``, ``str``, ``list[X]`` /
``typing.List[X]`` (nested), ``dict[str, X]``, ``typing.Optional[X]``,
``numpy.ndarray`` (nested lists of numbers), dataclasses and Drake's serializable
structs (``__fields__``; a schema vector given as a list, e.g. ``Transform.translation``,
is checked as numbers, three of them for a ``Transform``). Other types (variants) are left to ``yaml_load_typed``.

Required-if-given fields. A nested struct given in part takes its defaults for
the rest; where a default would silently change the task, the whole struct must
be given (:data:`REQUIRED_IN_SCENE`, :data:`REQUIRED_IN_SCENARIO`):

- ``stitch`` (in a scene, or ``scene.stitch`` in a scenario): ``p_i``, ``p_e`` and
  ``c`` — a stitch mixing given points with the default (experiment 1) ones is a
  different stitch from the one meant.
- ``scene`` in a scenario: its ``stitch`` — a scene given in a scenario replaces
  the preset ``experiment``'s, and without a stitch it would take experiment 1's
  whatever ``experiment`` says. (In scenario overrides this applies only when
  the scenario has no ``scene`` yet; otherwise the override edits that scene.)
"""

import collections.abc
import dataclasses
import difflib
import math
import types
import typing

import numpy as np
import yaml
from pydrake.common.schema import Transform
from pydrake.common.yaml import yaml_load_data

#: ``{struct path: (fields it must give, why)}`` — see the module docstring.
Required = typing.Mapping[str, typing.Tuple[typing.Tuple[str, ...], str]]

_STITCH_POINTS = (("p_i", "p_e", "c"), "a stitch needs p_i, p_e and c")
_SCENE_STITCH = (("stitch",), "a scene given in a scenario replaces the default scene, so it must give "
                              "its stitch (p_i, p_e and c)")
#: Required-if-given fields of a scene YAML.
REQUIRED_IN_SCENE: Required = {"stitch": _STITCH_POINTS}
#: Required-if-given fields of a scenario YAML.
REQUIRED_IN_SCENARIO: Required = {"scene": _SCENE_STITCH, "scene.stitch": _STITCH_POINTS}
#: Required-if-given fields of scenario overrides applied to a scenario that already has a scene.
REQUIRED_IN_SCENARIO_OVERRIDES: Required = {"scene.stitch": _STITCH_POINTS}


def check_yaml(text: str, schema: type, what: str, required: typing.Optional[Required] = None) -> dict:
    """Parses YAML ``text`` as ``yaml_load_typed`` does and checks it against ``schema``.

    Args:
      text: the YAML document (a mapping of the schema's fields).
      schema: a dataclass (or Drake serializable struct) type.
      what: how messages call the document's fields (``"scene"``, ``"scenario"``).
      required: ``{struct path: (fields, reason)}``: fields that must be given when
        the struct at that dotted path is given (``""`` is the document itself).
    Returns:
      The raw parsed mapping.
    Raises:
      ValueError: naming the first bad field (dotted path), what it expects and what
        it got; or the YAML does not parse or is not a mapping.
    """
    data = parse_yaml(text, what)
    check_data(data, schema, what, required)
    return data


def parse_yaml(text: str, what: str):
    """YAML ``text`` parsed as ``yaml_load_typed`` parses it, a duplicate key anywhere refused.

    Raises:
      ValueError: one line naming ``what``: the duplicate key and its lines, or where the
        YAML does not parse.
    """
    check_duplicate_keys(text, what)
    try:
        return yaml_load_data(text)
    except yaml.YAMLError as err:
        raise ValueError(f"{what} YAML does not parse: {_parse_error(err)}") from err
    except (AttributeError, TypeError) as err:  # Drake's loader reads every key as a string
        raise ValueError(f"{what} YAML: every key must be a string (a key such as 1, true or null names "
                         "no field)") from err


_MERGE_TAG = "tag:yaml.org,2002:merge"


def check_duplicate_keys(text: str, what: str) -> None:
    """Raises ValueError naming a key given twice in one mapping of YAML ``text``, and its line.

    YAML leaves a duplicate key's meaning to the loader, and PyYAML (which Drake's
    loaders use) silently keeps the last value: ``{guidance: true, guidance: false}``
    would run without guidance. Every mapping, nested ones included, is checked on
    the composed node tree (before any value is constructed), so the message gives
    the key's dotted path and the 1-based lines of both occurrences. Merge keys
    (``<<: *anchor``) are not duplicates: a key given next to a merge overrides the
    merged one, as YAML specifies.

    Raises:
      ValueError: ``"<what>: duplicate key 'operator.compliance' at line 3 (first given at line 2)"``;
        or ``"<what> YAML does not parse: ..."``.
    """
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as err:
        raise ValueError(f"{what} YAML does not parse: {_parse_error(err)}") from err
    seen_nodes, duplicates = set(), []
    stack = [(root, "")]
    while stack:
        node, path = stack.pop()
        if node is None or id(node) in seen_nodes:  # an alias shares its anchor's node
            continue
        seen_nodes.add(id(node))
        if isinstance(node, yaml.MappingNode):
            first_line = {}
            for key_node, value_node in node.value:
                if key_node.tag == _MERGE_TAG:
                    stack.append((value_node, path))
                    continue
                if isinstance(key_node, yaml.ScalarNode):
                    key, shown = (key_node.tag, key_node.value), key_node.value
                else:  # a complex key (rare): compared by its text
                    key, shown = (key_node.tag, _node_text(key_node)), _node_text(key_node)
                line = key_node.start_mark.line + 1
                dotted = f"{path}.{shown}" if path else shown
                if key in first_line:
                    duplicates.append((line, dotted, first_line[key]))
                else:
                    first_line[key] = line
                stack.append((value_node, dotted))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((item, f"{path}[{k}]") for k, item in enumerate(node.value))
    if duplicates:  # the first in the text
        line, dotted, first = min(duplicates)
        raise ValueError(f"{what}: duplicate key '{dotted}' at line {line} (first given at line {first})")


def _parse_error(err: yaml.YAMLError) -> str:
    """PyYAML's error in one line: what is wrong and where (1-based line and column)."""
    if isinstance(err, yaml.MarkedYAMLError) and err.problem_mark is not None:
        mark = err.problem_mark
        context = f" ({err.context})" if err.context else ""
        return f"{err.problem}{context} at line {mark.line + 1}, column {mark.column + 1}"
    return " ".join(str(err).split())


def _node_text(node) -> str:
    if isinstance(node, yaml.ScalarNode):
        return node.value
    if isinstance(node, yaml.SequenceNode):
        return "[" + ", ".join(_node_text(n) for n in node.value) + "]"
    return "{" + ", ".join(f"{_node_text(k)}: {_node_text(v)}" for k, v in node.value) + "}"


def check_data(data, schema: type, what: str, required: typing.Optional[Required] = None) -> None:
    """:func:`check_yaml` on already parsed YAML data."""
    if not isinstance(data, collections.abc.Mapping):
        raise ValueError(f"{what} YAML must be a mapping of {schema.__name__} fields; got {_show(data)}")
    _Checker(what, required or {}).struct(data, schema, "")


def check_instance(obj, prefix: str = "") -> None:
    """Checks the Python types of a config dataclass's fields against its type hints, nested too.

    The ``validate()`` methods call this first, so a scenario built in Python with
    ``None`` for a section, a string or a bool where a number belongs, or a mapping
    where a list belongs fails with a ``ValueError`` naming the field (dotted path
    below ``prefix``) instead of an ``AttributeError`` or NumPy ``TypeError`` from
    inside. Numbers are Python or NumPy ints and floats (an int is a float; a bool
    is neither); lists may be lists, tuples or 1-D arrays. Sizes and ranges are left
    to the ``validate()`` methods.

    Raises:
      ValueError: ``"operator.stiffness[1] must be a number; got 'stiff' (str)"``,
        ``"operator must be an OperatorConfig; got None"``.
    """
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        _check_python(getattr(obj, f.name), hints[f.name], prefix + f.name)


def _check_python(value, hint, path: str) -> None:
    from drake_suture._checks import _show, is_number

    def fail(expected: str):
        raise ValueError(f"{path} must be {expected}; got {_show(value)}")

    inner = _optional_inner(hint)
    if inner is not None:
        if value is not None:
            try:
                _check_python(value, inner, path)
            except ValueError as err:
                if str(err).startswith(f"{path} must be "):  # the value itself, not an entry of it
                    fail(_describe_python(hint))
                raise
        return
    origin = typing.get_origin(hint)
    if hint is float:
        if not is_number(value):
            fail("a number")
    elif hint is int:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            fail("an integer")
    elif hint is bool:
        if not isinstance(value, (bool, np.bool_)):
            fail("True or False")
    elif hint is str:
        if not isinstance(value, str):
            fail("a string")
    elif origin in (list, collections.abc.Sequence):
        if not isinstance(value, (list, tuple, np.ndarray)) or (isinstance(value, np.ndarray) and value.ndim == 0):
            fail(_describe_python(hint))
        (item,) = typing.get_args(hint) or (typing.Any,)
        if item is not typing.Any:
            for k, v in enumerate(value):
                _check_python(v, item, f"{path}[{k}]")
    elif origin in (dict, collections.abc.Mapping):
        if not isinstance(value, collections.abc.Mapping):
            fail("a mapping")
    elif dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if not isinstance(value, hint):
            fail(_describe_python(hint))
        check_instance(value, path + ".")
    # Anything else (Drake config structs, Any): left to the validate() methods.


def _describe_python(hint) -> str:
    """What a Python value of type ``hint`` is, for messages."""
    inner = _optional_inner(hint)
    if inner is not None:
        return f"{_describe_python(inner)} or None"
    if typing.get_origin(hint) in (list, collections.abc.Sequence):
        (item,) = typing.get_args(hint) or (typing.Any,)
        if item is typing.Any:
            return "a list"
        return "a list of " + {float: "numbers", int: "integers", bool: "booleans", str: "strings"}.get(
            item, _describe_python(item).replace("a list", "lists", 1))
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        article = "an" if hint.__name__[0] in "AEIOU" else "a"
        return f"{article} {hint.__name__}"
    return {float: "a number", int: "an integer", bool: "True or False", str: "a string"}.get(hint, str(hint))


def _fields(schema) -> typing.Optional[typing.Dict[str, typing.Any]]:
    """``{name: type}`` of a dataclass or a Drake serializable struct; None for other types."""
    if dataclasses.is_dataclass(schema) and isinstance(schema, type):
        hints = typing.get_type_hints(schema)
        return {f.name: hints[f.name] for f in dataclasses.fields(schema)}
    fields = getattr(schema, "__fields__", None)
    if isinstance(fields, tuple) and all(hasattr(f, "name") and hasattr(f, "type") for f in fields):
        return {f.name: f.type for f in fields}
    return None


def _optional_inner(hint):
    """``X`` for ``Optional[X]`` (``Union[X, None]``, ``X | None``); None otherwise."""
    origin = typing.get_origin(hint)
    if origin is typing.Union or (hasattr(types, "UnionType") and origin is types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(hint)) == 2:
            return args[0]
    return None


def describe(hint, plural: bool = False) -> str:
    """What a value of type ``hint`` looks like in YAML, for messages."""
    if hint is float:
        return "numbers" if plural else "a number"
    if hint is int:
        return "integers" if plural else "an integer"
    if hint is bool:
        return "booleans (true/false)" if plural else "true or false"
    if hint is str:
        return "strings" if plural else "a string"
    if hint is np.ndarray:
        return "arrays of numbers" if plural else "a (nested) list of numbers"
    inner = _optional_inner(hint)
    if inner is not None:
        return f"{describe(inner, plural)} or null"
    origin = typing.get_origin(hint)
    if origin in (list, collections.abc.Sequence):
        (item,) = typing.get_args(hint) or (typing.Any,)
        return ("lists" if plural else "a list") + (f" of {describe(item, True)}" if item is not typing.Any else "")
    if origin in (dict, collections.abc.Mapping):
        return "mappings" if plural else "a mapping"
    name = getattr(hint, "__name__", str(hint))
    return f"mappings of {name} fields" if plural else f"a mapping of {name} fields"


def _show(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and math.isnan(value):
        return "NaN"
    if isinstance(value, collections.abc.Mapping):
        text = "a mapping " + repr(dict(value))
    elif isinstance(value, list):
        text = "a list " + repr(value)
    else:
        text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _int_text(value) -> bool:
    """A string Python's ``int`` reads (``yaml_load_typed`` parses those)."""
    if type(value) is not str:
        return False
    try:
        int(value)
    except ValueError:
        return False
    return True


class _Checker:
    def __init__(self, what: str, required: Required):
        self._what = what
        self._required = required

    def _fail(self, path: str, hint, value):
        raise ValueError(f"{self._what} field '{path}': expected {describe(hint)}, got {_show(value)}")

    def struct(self, data, schema, path: str) -> None:
        fields = _fields(schema)
        if not isinstance(data, collections.abc.Mapping):
            self._fail(path, schema, data)
        prefix = f"{path}." if path else ""
        for key in data:
            if not isinstance(key, str):
                raise ValueError(f"{self._what}: field names are strings; got {_show(key)} in "
                                 f"{'the document' if not path else repr(path)} (known: {', '.join(fields)})")
            if key == "_tag":  # a variant's tag (yaml_load_data); yaml_load_typed checks it
                continue
            if key not in fields:
                close = difflib.get_close_matches(str(key), list(fields), n=1)
                hint = f"did you mean '{close[0]}'? " if close else ""
                raise ValueError(f"{self._what}: unknown field '{prefix}{key}' ({hint}known: {', '.join(fields)})")
        needed, reason = self._required.get(path, ((), ""))
        for name in needed:
            if name not in data:
                raise ValueError(f"{self._what} field '{prefix}{name}' is missing: {reason}")
        for name, hint in fields.items():
            if name in data:
                self.value(data[name], hint, prefix + name)
        if schema is Transform:
            self._transform(data, prefix)

    def _transform(self, data, prefix: str) -> None:
        """A ``schema.Transform``'s translation (3 finite numbers) and rotation (``!Rpy {deg: [r, p, y]}``,
        ``!AngleAxis {angle_deg, axis}`` with a non-zero axis, or ``!Identity {}``), before Drake reads it."""
        def number(x):
            """``x`` as a float (YAML may give ``1e-300`` as text), or None if it is no finite number."""
            if type(x) is str:
                try:
                    x = float(x)
                except ValueError:
                    return None
            return float(x) if type(x) in (int, float) and math.isfinite(x) else None

        def numbers(value, n, where, unit):
            values = [number(x) for x in value] if isinstance(value, list) else []
            if len(values) != n or None in values:
                raise ValueError(f"{self._what} field '{prefix}{where}': expected a list of {n} finite numbers "
                                 f"[{unit}], got {_show(value)}")
            return values

        if "translation" in data:
            numbers(data["translation"], 3, "translation", "m")
        if "rotation" not in data:
            return
        rot = data["rotation"]
        forms = "!Rpy {deg: [roll, pitch, yaw]}, !AngleAxis {angle_deg: a, axis: [x, y, z]} or !Identity {}"
        tag = rot.get("_tag") if isinstance(rot, collections.abc.Mapping) else None
        if tag not in ("!Rpy", "!AngleAxis", "!Identity"):
            raise ValueError(f"{self._what} field '{prefix}rotation': expected {forms} (a fixed rotation), got "
                             f"{_show(rot) if tag is None else tag}")
        keys = {"!Rpy": {"deg"}, "!AngleAxis": {"angle_deg", "axis"}, "!Identity": set()}[tag]
        extra = set(rot) - keys - {"_tag"}
        if extra:
            raise ValueError(f"{self._what} field '{prefix}rotation': {tag} takes {', '.join(sorted(keys)) or 'no fields'}; "
                             f"got {', '.join(sorted(map(str, extra)))}")
        if tag == "!Rpy":
            numbers(rot.get("deg"), 3, "rotation.deg", "deg")
        elif tag == "!AngleAxis":
            angle = rot.get("angle_deg")
            if number(angle) is None:
                raise ValueError(f"{self._what} field '{prefix}rotation.angle_deg': expected a finite number [deg], "
                                 f"got {_show(angle)}")
            axis = numbers(rot.get("axis"), 3, "rotation.axis", "a direction")
            if math.sqrt(sum(x * x for x in axis)) < 1e-9:
                raise ValueError(f"{self._what} field '{prefix}rotation.axis': expected a non-zero direction, got "
                                 f"{_show(axis)}")

    def value(self, value, hint, path: str, shown=None) -> None:
        """Checks one value; ``shown`` is the type a failure names (the Optional around ``hint``)."""
        shown = hint if shown is None else shown
        if hint is float:
            self._number(value, path, shown)
        elif hint is int:
            if not (type(value) is int or (type(value) is float and value.is_integer()) or _int_text(value)):
                self._fail(path, shown, value)
        elif hint is bool:
            if not (type(value) is bool or value in ("true", "false")):
                self._fail(path, shown, value)
        elif hint is str:
            if type(value) is not str:
                self._fail(path, shown, value)
        elif hint is np.ndarray:
            self._array(value, path, shown)
        elif _optional_inner(hint) is not None:
            if value is not None:
                self.value(value, _optional_inner(hint), path, shown=hint)
        elif typing.get_origin(hint) is typing.Union and np.ndarray in typing.get_args(hint) \
                and isinstance(value, list):  # a schema vector given as a plain list (Transform.translation)
            self._array(value, path, np.ndarray)
        elif typing.get_origin(hint) in (list, collections.abc.Sequence):
            if not isinstance(value, list):
                self._fail(path, shown, value)
            (item,) = typing.get_args(hint) or (typing.Any,)
            for k, v in enumerate(value):
                self.value(v, item, f"{path}[{k}]")
        elif typing.get_origin(hint) in (dict, collections.abc.Mapping):
            if not isinstance(value, collections.abc.Mapping):
                self._fail(path, shown, value)
            args = typing.get_args(hint)
            for k, v in value.items():
                if args:
                    self.value(v, args[1], f"{path}.{k}")
        elif _fields(hint) is not None:
            if not isinstance(value, collections.abc.Mapping):
                self._fail(path, shown, value)
            self.struct(value, hint, path)
        # Anything else (variants, Any): left to yaml_load_typed.

    def _number(self, value, path: str, shown=float) -> None:
        if type(value) is int:
            return
        x = value
        if type(value) is str:
            try:
                x = float(value)
            except ValueError:
                self._fail(path, shown, value)
        elif type(value) is not float:
            self._fail(path, shown, value)
        if math.isnan(x):
            raise ValueError(f"{self._what} field '{path}': expected a number, got NaN")

    def _array(self, value, path: str, shown=np.ndarray) -> None:
        if not isinstance(value, list):
            self._fail(path, shown, value)
        for k, v in enumerate(value):
            if isinstance(v, list):
                self._array(v, f"{path}[{k}]")
            else:
                self._number(v, f"{path}[{k}]")


__all__ = ["check_yaml", "check_data", "parse_yaml", "check_duplicate_keys", "check_instance", "describe", "REQUIRED_IN_SCENE",
           "REQUIRED_IN_SCENARIO", "REQUIRED_IN_SCENARIO_OVERRIDES"]
