"""The machinery that checks a scene against its declaration (`netdsl.scene.schema`).

A declaration is data: a `Key` per scene key (type, default, unit, meaning, choices, range),
nested dicts for tables ("*" for any name), and `Rule`s across keys. `fill` checks each value
and fills the defaults; `check_rules` runs the rules in order. Every failure is a SceneError
naming the dotted key; an unknown key suggests the nearest known one.
"""

from __future__ import annotations

import copy
import difflib
import math
from typing import Any, Callable, NamedTuple

from netdsl.errors import SceneError

NUMBER = (int, float)
REQUIRED = object()
"""The default of a key that must be given."""


class Range(NamedTuple):
    """low <= value <= high (either bound None: unbounded; `open_*`: strict)."""

    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False

    def holds(self, value) -> bool:
        low_ok = self.low is None or (value > self.low if self.open_low else value >= self.low)
        high_ok = self.high is None or (value < self.high if self.open_high
                                        else value <= self.high)
        return low_ok and high_ok

    def text(self) -> str:
        """E.g. "> 0", "1..1000", "0 <= x < 1"."""
        if self.high is None:
            return f"{'>' if self.open_low else '>='} {self.low:g}"
        if self.low is None:
            return f"{'<' if self.open_high else '<='} {self.high:g}"
        if not (self.open_low or self.open_high):
            return f"{self.low:g}..{self.high:g}"
        return (f"{self.low:g} {'<' if self.open_low else '<='} x "
                f"{'<' if self.open_high else '<='} {self.high:g}")


class Key(NamedTuple):
    """One scene key: accepted type(s), default (REQUIRED: must be given; None: optional, no
    default), unit, meaning, allowed values (`choices`, empty: any) and `range` (numbers)."""

    types: Any
    default: Any
    unit: str = ""
    doc: str = ""
    choices: tuple = ()
    range: Range | None = None


class Rule(NamedTuple):
    """A rule across keys: `holds(facts)` is true for a valid scene, else a SceneError at
    `key` says `doc` (plus `detail(facts)`). `holds` may raise its own, more precise
    SceneError (e.g. a law that it builds)."""

    key: str
    doc: str
    holds: Callable[[Any], bool]
    detail: Callable[[Any], str] | None = None


def closest(name: str, candidates) -> str | None:
    """The candidate nearest to `name` (a likely misspelling of it), or None."""
    match = difflib.get_close_matches(name, [str(c) for c in candidates], n=1, cutoff=0.6)
    return match[0] if match else None


def suggestion(name: str, candidates, prefix: str = "") -> str:
    """"; did you mean PREFIXmatch?" for the candidate nearest to `name`, or ""."""
    match = closest(name, candidates)
    return f"; did you mean {prefix}{match}?" if match else ""


def type_name(types) -> str:
    types = types if isinstance(types, tuple) else (types,)
    if tuple(types) == NUMBER:
        return "number"
    names = {"str": "string", "int": "integer", "bool": "boolean", "list": "list",
             "float": "number"}
    return " or ".join(names.get(t.__name__, t.__name__) for t in types)


def _has_type(value, types) -> bool:
    types = types if isinstance(types, tuple) else (types,)
    if isinstance(value, bool) and bool not in types:
        return False
    return isinstance(value, types)


def check_value(value, spec: Key, key: str, file: str) -> None:
    """Type, finiteness, choices and range of one given value."""
    if not _has_type(value, spec.types):
        raise SceneError(f"expected {type_name(spec.types)}, got {type(value).__name__} "
                         f"{value!r}", file=file, key=key)
    if isinstance(value, float) and not math.isfinite(value):
        raise SceneError(f"value must be finite, got {value}", file=file, key=key)
    if spec.choices and str(value) not in {str(c) for c in spec.choices}:
        raise SceneError(f"unknown value {value!r} (one of "
                         f"{', '.join(str(c) for c in spec.choices)})"
                         + suggestion(str(value), spec.choices), file=file, key=key)
    if spec.range is not None and value is not None and not spec.range.holds(value):
        raise SceneError(f"must be {spec.range.text()}, got {value!r}", file=file, key=key)


def _unknown_key(schema: dict, key: str, prefix: str, file: str) -> SceneError:
    known = [k for k in schema if k != "*"]
    where = f"[{prefix.rstrip('.')}]" if prefix else "the top level"
    wildcard = schema.get("*")
    tail = f"; any other name here is {wildcard.doc}" if wildcard is not None else ""
    return SceneError(f"unknown key{suggestion(key, known, prefix)} (keys of {where}: "
                      f"{', '.join(known)}{tail})", file=file, key=prefix + key)


def fill(schema: dict, data, prefix: str, file: str, optional: set[str]) -> dict:
    """`data` checked key by key against `schema`, with defaults filled in; a table in
    `optional` (dotted) that is absent is None."""
    if not isinstance(data, dict):
        raise SceneError("expected a table", file=file, key=prefix.rstrip(".") or None)
    out: dict[str, Any] = {}
    wildcard = schema.get("*")
    for key, value in data.items():
        spec = schema.get(key, wildcard)
        if spec is None or (key not in schema and len(schema) > 1
                            and not _has_type(value, wildcard.types)):
            raise _unknown_key(schema, key, prefix, file)
        if isinstance(spec, dict):
            out[key] = fill(spec, value, f"{prefix}{key}.", file, optional)
        else:
            check_value(value, spec, prefix + key, file)
            out[key] = value
    for key, spec in schema.items():
        if key == "*" or key in out:
            continue
        if isinstance(spec, dict):
            absent = f"{prefix}{key}" in optional
            out[key] = None if absent else fill(spec, {}, f"{prefix}{key}.", file, optional)
        elif spec.default is REQUIRED:
            raise SceneError("required key is missing", file=file, key=prefix + key)
        else:
            out[key] = copy.deepcopy(spec.default)
    return out


def given_keys(raw: dict, prefix: str = "") -> set[str]:
    """The dotted keys written in a scene (tables and values)."""
    keys = set()
    for key, value in raw.items():
        keys.add(prefix + key)
        if isinstance(value, dict):
            keys |= given_keys(value, f"{prefix}{key}.")
    return keys


def check_rules(rules, facts) -> None:
    """Each rule in order; the first that does not hold is a SceneError at its key."""
    for rule in rules:
        if not rule.holds(facts):
            detail = rule.detail(facts) if rule.detail else ""
            raise SceneError(rule.doc + detail, file=facts.file, key=rule.key)


def walk(schema: dict, prefix: str = ""):
    """(dotted key, Key) of every key of a declaration, "*" as NAME, in order; a table as
    (dotted name, None) before its keys."""
    for key, spec in schema.items():
        dotted = prefix + ("NAME" if key == "*" else key)
        if isinstance(spec, dict):
            yield dotted, None
            yield from walk(spec, dotted + ".")
        else:
            yield dotted, spec
