"""YAML documents (ViSP's pose files, easy_handeye's samples, a ROS 2 bag's metadata),
read safely, bounded and strictly.

Safely and bounded: PyYAML's safe loader (on libyaml when PyYAML has it), at most
MAX_YAML_NODES values and MAX_YAML_DEPTH levels with aliases expanded, counted on the
parser's events before anything is built: a "billion laughs" document is refused at the
alias that crosses the bound instead of being expanded, while an anchor and its aliases
for one object written twice (what PyYAML's dumper writes) are read.

Strictly, where YAML 1.1 (PyYAML's) is lenient: a key twice in one mapping is refused
(PyYAML keeps the last without a word); numbers are resolved only in the forms the
tools write, plain decimals and exponents (``12``, ``-0.5``, ``1e-05``, ``.inf``):
``1_0`` (10 to YAML 1.1), ``0x10``, ``0o17``, ``017`` (octal), ``1:30`` (base 60) stay
strings, which a number field then refuses naming the file and the key; every string is
valid text (no NUL, no lone surrogate).
"""

from __future__ import annotations

import re

import yaml

from ...errors import CalibrationError
from ...model import checks, limits
from ...model.checks import Where
from .validate import spells_number, text_number

_INT_TAG, _FLOAT_TAG = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"
#: The number forms resolved as numbers (everything else is a string).
_INT = re.compile(r"[-+]?(?:0|[1-9][0-9]*)")
_FLOAT = re.compile(r"[-+]?(?:[0-9]+\.[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?"
                    r"|[-+]?[0-9]+[eE][-+]?[0-9]+")
_SPECIAL = {".inf": float("inf"), "+.inf": float("inf"), "-.inf": float("-inf"),
            ".nan": float("nan")}
_LEADING_ZERO = re.compile(r"[-+]?0[0-9]")


class _Refused(Exception):
    def __init__(self, mark, message: str):
        super().__init__(message)
        self.mark = mark


_BASE = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class StrictLoader(_BASE):
    """PyYAML's safe loader (libyaml's parser when PyYAML has it: a 16 MiB document
    composed by the pure-Python one takes minutes) with decimal numbers only."""


StrictLoader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag not in (_INT_TAG, _FLOAT_TAG)]
    for first, resolvers in _BASE.yaml_implicit_resolvers.items()}
StrictLoader.add_implicit_resolver(_INT_TAG, re.compile(_INT.pattern + r"\Z"),
                                   list("-+0123456789"))
StrictLoader.add_implicit_resolver(
    _FLOAT_TAG, re.compile(rf"(?:{_FLOAT.pattern}|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))\Z"),
    list("-+0123456789."))


def _strict_int(loader, node) -> int:
    """An int tag (``!!int`` too) holds a plain decimal, not 0x10, 1_0 or 1:30."""
    value = loader.construct_scalar(node)
    if not _INT.fullmatch(value):
        raise yaml.constructor.ConstructorError(
            None, None, f"{value!r} is not a decimal whole number", node.start_mark)
    return int(value)


def _strict_float(loader, node) -> float:
    value = loader.construct_scalar(node)
    if value.lower() in _SPECIAL:
        return _SPECIAL[value.lower()]
    if not (_FLOAT.fullmatch(value) or _INT.fullmatch(value)):
        raise yaml.constructor.ConstructorError(
            None, None, f"{value!r} is not a decimal number", node.start_mark)
    return float(value)


StrictLoader.add_constructor(_INT_TAG, _strict_int)
StrictLoader.add_constructor(_FLOAT_TAG, _strict_float)


def _check_events(text: str) -> None:
    """Bounds checked on the parser's events, before any node is composed: at most
    MAX_YAML_NODES values and MAX_YAML_DEPTH levels *as expanded*, an alias counting as
    the node it stands for (so that a "billion laughs" document of nested aliases is
    refused at the alias that crosses the bound, after a few hundred events, instead of
    being expanded by whoever walks the result); an alias to a node that contains it
    (a recursive structure) is refused too, and a key twice in one mapping.  This pass
    over libyaml's events costs about a second at the bound."""
    values, depth = 0, 0
    open_nodes = []   # (anchor, values before it, deepest level inside it so far)
    mappings = []     # per open node: for a mapping [keys seen, next is a key], else None
    sizes = {}        # anchor -> (values, levels) of its node once complete
    loader = StrictLoader(text)
    try:
        while loader.check_event():
            event = loader.get_event()
            if isinstance(event, (yaml.StreamStartEvent, yaml.StreamEndEvent,
                                  yaml.DocumentStartEvent, yaml.DocumentEndEvent)):
                continue
            if isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
                anchor, before, deepest = open_nodes.pop()
                mappings.pop()
                if anchor is not None:
                    sizes[anchor] = (values - before, deepest - depth + 1)
                depth -= 1
                if open_nodes:
                    a, b, d = open_nodes[-1]
                    open_nodes[-1] = (a, b, max(d, deepest))
                continue
            if mappings and mappings[-1] is not None:
                _key_or_value(mappings[-1], event)
            if isinstance(event, yaml.AliasEvent):
                if event.anchor not in sizes:
                    if any(a == event.anchor for a, _, _ in open_nodes):
                        raise _Refused(event.start_mark, f"the alias *{event.anchor} stands"
                                       " for a node that contains it (a recursive structure)")
                    continue  # an undefined alias: the composer says so
                count, levels = sizes[event.anchor]
            else:
                count, levels = 1, 1
            values += count
            reach = depth + levels
            if open_nodes:
                a, b, d = open_nodes[-1]
                open_nodes[-1] = (a, b, max(d, reach))
            if values > limits.MAX_YAML_NODES:
                raise _Refused(event.start_mark, f"more than {limits.MAX_YAML_NODES} values"
                               " (aliases expanded); a document of aliases that stand for"
                               " billions of values is refused")
            if reach > limits.MAX_YAML_DEPTH:
                raise _Refused(event.start_mark,
                               f"nested more than {limits.MAX_YAML_DEPTH} levels deep")
            if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
                depth += 1
                open_nodes.append((event.anchor, values - 1, depth))
                mappings.append([{}, True] if isinstance(event, yaml.MappingStartEvent)
                                else None)
            elif isinstance(event, yaml.ScalarEvent) and event.anchor is not None:
                sizes[event.anchor] = (1, 1)
    finally:
        loader.dispose()


def _key_or_value(mapping: list, event) -> None:
    """Mappings alternate key, value: a scalar key seen before in this mapping is refused."""
    keys, is_key = mapping
    mapping[1] = not is_key
    if not is_key or not isinstance(event, yaml.ScalarEvent) or event.value == "<<":
        return
    if event.value in keys:
        raise _Refused(event.start_mark, f"the key {checks.shown(event.value)!r} appears"
                       f" twice in one mapping (first at line {keys[event.value]}); keep one"
                       " (a YAML reader would take the last without a word)")
    keys[event.value] = event.start_mark.line + 1


def parse_yaml(text: str, where: str):
    """A YAML document (one) from text, with the bounds and rules of the module docstring."""
    loader = None
    try:
        _check_events(text)
        loader = StrictLoader(text)  # its reader refuses control characters
        doc = loader.get_single_data()
    except _Refused as exc:
        line = f" at line {exc.mark.line + 1}" if exc.mark is not None else ""
        raise CalibrationError(f"{where}: refused{line}: {exc}") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        at = f" at line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
        raise CalibrationError(_one_line(f"{where}: invalid YAML{at}:"
                                         f" {exc.problem or exc.context}")) from None
    except yaml.YAMLError as exc:
        raise CalibrationError(_one_line(f"{where}: invalid YAML ({exc})")) from None
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:
        # int('9' * 5000), a date like 2001-13-45, an unhashable key
        raise CalibrationError(_one_line(f"{where}: a value YAML cannot read"
                                         f" ({type(exc).__name__}: {exc})")) from None
    finally:
        if loader is not None:
            loader.dispose()
    checks.document_text(doc, Where(where))
    return doc


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def yaml_number(value, where, what: str = "a number") -> float:
    """A number of a YAML file.  YAML 1.1 reads ``1e-05`` (what a C++ stream writes,
    ViSP's files among them) as a string, and the loader here leaves every form but
    plain decimals as strings: a string is read as the decimal number it spells
    (:func:`text_number`), ``017`` refused (octal to YAML 1.1, 17 to a person), anything
    else goes to :func:`checks.real`."""
    if isinstance(value, str):
        token = value.strip()
        if not spells_number(token):
            checks.fail(where, f"expected {what}, got {checks.kind(value)} (numbers are"
                        " written as plain decimals, e.g. 0.25 or 1e-05)")
        if _LEADING_ZERO.match(token):
            checks.fail(where, f"{checks.shown(token)!r} has a leading zero (octal to YAML"
                        " 1.1): write the number without it")
        return text_number(token, where, what)
    return checks.real(value, where, what=what)


__all__ = ["StrictLoader", "parse_yaml", "yaml_number"]
