"""Schema errors as messages: ``mission field 'section.key' = value: what is allowed``.

pydantic reports each problem with a location (``('trajectory', 'hover', 'position', 1)``:
a table, the tag of the trajectory kind, a key, a list index), a type and its bounds. Here the
location becomes the dotted TOML key (tags and indices dropped, the index named in the text),
the value is shown short, and the type becomes the allowed values in words. A key that is
missing where an unknown key sits in the same table names that key as the likely
misspelling.
"""

from __future__ import annotations

import difflib
import reprlib
import types
import typing
from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo
from pydantic_core import ErrorDetails

from groundstation.mission.schema import MissionFile

MAX_REPORTED = 10
"""Problems listed in one message (the rest are counted)."""


class _TomlRepr(reprlib.Repr):
    def repr_bool(self, x: bool, level: int) -> str:
        return "true" if x else "false"


_short = _TomlRepr()
_short.maxlevel = 2
_short.maxlist = 6
_short.maxdict = 4
_short.maxstring = 60
_short.maxother = 60


def show(value: Any) -> str:
    """A value as the file would spell it, cut short (a 10 MB string stays one line)."""
    return _short.repr(value)


def _unwrap(annotation: Any) -> Any:
    while typing.get_origin(annotation) is typing.Annotated:
        annotation = typing.get_args(annotation)[0]
    return annotation


def _union_members(annotation: Any) -> tuple[Any, ...]:
    """The members of a union, nested unions flattened, ``None`` dropped (``X | None``)."""
    if typing.get_origin(annotation) not in (typing.Union, types.UnionType):
        return ()
    members: list[Any] = []
    for a in typing.get_args(annotation):
        a = _unwrap(a)
        if a is type(None):
            continue
        members.extend(_union_members(a) or (a,))
    return tuple(members)


def _tag(model: type[BaseModel]) -> str | None:
    field = model.model_fields.get("kind")
    if field is None:
        return None
    args = typing.get_args(_unwrap(field.annotation))
    return str(args[0]) if typing.get_origin(_unwrap(field.annotation)) is typing.Literal else None


class _Place:
    """Where a location points: the dotted key, the table (model) it is in, its field."""

    def __init__(self, loc: Sequence[int | str]) -> None:
        self.keys: list[str] = []
        self.path: list[int | str] = []  # the keys with a table list's index ([[vehicles]])
        self.index: int | None = None
        self.table: type[BaseModel] | None = MissionFile
        self.field: FieldInfo | None = None
        annotation: Any = MissionFile
        for part in loc:
            annotation = _unwrap(annotation)
            if isinstance(part, int):
                lists = [m for m in _union_members(annotation) if typing.get_origin(m) is list]
                annotation = lists[0] if lists else annotation
                args = typing.get_args(annotation)
                annotation = _unwrap(args[0]) if args else Any
                if isinstance(annotation, type) and issubclass(annotation, BaseModel):
                    # an entry of a list of tables: named in the key, 'vehicles[1].uri'
                    self.keys[-1] = f"{self.keys[-1]}[{part}]"
                    self.path.append(part)
                    continue
                if self.index is None:
                    self.index = part
                continue
            union = _union_members(annotation)
            if (
                union
                and isinstance(part, str)
                and not any(isinstance(m, type) and issubclass(m, BaseModel) for m in union)
            ):
                continue  # a union of plain values: pydantic names the member, not a key
            members = [m for m in union if isinstance(m, type)]
            if members and isinstance(part, str):
                tagged = [m for m in members if _tag(m) == part]
                if tagged:  # the discriminator's tag: not a key of the file
                    annotation = tagged[0]
                    continue
                models = [m for m in members if issubclass(m, BaseModel)]
                annotation = models[0] if models else Any
                annotation = _unwrap(annotation)
            if isinstance(annotation, type) and issubclass(annotation, BaseModel):
                self.table = annotation
                self.field = annotation.model_fields.get(str(part))
                annotation = self.field.annotation if self.field else Any
            else:
                self.table, self.field, annotation = None, None, Any
            self.keys.append(str(part))
            self.path.append(str(part))
        self.annotation = _unwrap(annotation)

    @property
    def name(self) -> str:
        return ".".join(self.keys)

    @property
    def section(self) -> str:
        return ".".join(self.keys[:-1])

    def is_table(self) -> bool:
        a = self.annotation
        for m in _union_members(a) or (a,):
            if isinstance(m, type) and issubclass(m, BaseModel):
                return True
        return False


def _value_at(data: Any, keys: Sequence[int | str]) -> Any:
    for k in keys:
        if isinstance(k, int):
            if not isinstance(data, list) or not 0 <= k < len(data):
                return None
        elif not isinstance(data, dict) or k not in data:
            return None
        data = data[k]
    return data


def _allowed_keys(table: type[BaseModel] | None) -> list[str]:
    keys = list(table.model_fields) if table is not None else []
    return sorted(keys, key=lambda k: k != "kind")  # the trajectory's kind first


def _problem(err: ErrorDetails, place: _Place) -> str:
    kind = err["type"]
    ctx = err.get("ctx") or {}
    described = place.field.description if place.field and place.field.description else ""
    about = f" ({described})" if described else ""
    entry = f"entry {place.index + 1}: " if place.index is not None else ""
    interval = _interval(place)
    within = f" in {interval}" if interval else ""
    match kind:
        case "greater_than_equal":
            return f"{entry}must be ≥ {ctx['ge']}; allowed: {interval}{about}"
        case "greater_than":
            return f"{entry}must be > {ctx['gt']}; allowed: {interval}{about}"
        case "less_than_equal":
            return f"{entry}must be ≤ {ctx['le']}; allowed: {interval}{about}"
        case "float_type" | "float_parsing" | "finite_number":
            return f"{entry}expected a finite number{within}{about}"
        case "int_type" | "int_parsing" | "int_from_float":
            return f"{entry}expected an integer{within}{about}"
        case "bool_type" | "bool_parsing":
            return "expected true or false"
        case "string_type":
            return f"expected a string{about}"
        case "string_too_long":
            return f"longer than {ctx['max_length']} characters; shorten it"
        case "string_too_short":
            return f"empty; give a value{about}"
        case "string_pattern_mismatch":
            return f"use {described}" if described else f"must match {ctx['pattern']}"
        case "too_short" | "too_long" | "list_type" | "tuple_type":
            lo, hi = _length_bounds(place)
            count = f"{lo} entries" if lo == hi else f"{lo} to {hi} entries"
            return f"expected a list of {count}{about}"
        case "enum" | "literal_error":
            return f"allowed: {ctx['expected']}"
        case "model_type" | "model_attributes_type" | "dict_type":
            return "expected a table"
        case _:
            return str(err["msg"])


def _constraints(place: _Place) -> list[Any]:
    """Every constraint object (annotated_types, FieldInfo) on the field at ``place``,
    through ``Annotated``, ``X | None`` and a list's item type."""
    found: list[Any] = []
    pending: list[Any] = list(place.field.metadata) if place.field else []
    if place.field is not None:
        pending.append(place.field.annotation)
    while pending:
        item = pending.pop()
        if typing.get_origin(item) in (typing.Annotated, list) or _union_members(item):
            pending.extend(typing.get_args(item))
        else:
            found.append(item)
            pending.extend(getattr(item, "metadata", None) or [])
    return found


def _interval(place: _Place) -> str:
    """The allowed values of a bounded number, e.g. ``(0.05, 1.5]`` ('' if unbounded)."""
    lo = hi = None
    lo_open = False
    for c in _constraints(place):
        if getattr(c, "ge", None) is not None:
            lo, lo_open = c.ge, False
        if getattr(c, "gt", None) is not None:
            lo, lo_open = c.gt, True
        if getattr(c, "le", None) is not None:
            hi = c.le
    if lo is None or hi is None:
        return ""
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"


def _length_bounds(place: _Place) -> tuple[int, int]:
    """(min, max) entries of the list at ``place``."""
    lo, hi = 0, 0
    for c in _constraints(place):
        lo = getattr(c, "min_length", None) or lo
        hi = getattr(c, "max_length", None) or hi
    return lo, hi


def _line(err: ErrorDetails, data: Any, unknown: dict[str, list[str]]) -> str:
    kind = err["type"]
    place = _Place(err["loc"])
    name = place.name
    if kind == "extra_forbidden":
        allowed = _allowed_keys(place.table)
        close = difflib.get_close_matches(place.keys[-1], allowed, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        where = place.section or "top level"
        return (
            f"mission field '{name}': unknown key; {hint}allowed in [{where}]: {', '.join(allowed)}"
        )
    if kind == "missing":
        if place.is_table():
            what = f"add a [{name}] table"
        else:
            described = place.field.description if place.field else None
            interval = _interval(place)
            what = "add it" + (f", a number in {interval}" if interval else "")
            what += f" ({described})" if described else ""
        extras = unknown.get(place.section, [])
        guess = difflib.get_close_matches(place.keys[-1], extras, n=1, cutoff=0.5)
        if not guess and len(extras) == 1:
            guess = extras
        typo = (
            f" (the unknown key '{place.section + '.' if place.section else ''}{guess[0]}' "
            f"looks like a misspelling of it)"
            if guess
            else ""
        )
        return f"mission field '{name}': missing; {what}{typo}"
    if kind == "union_tag_not_found":
        tags = ", ".join(
            repr(_tag(m)) for m in _union_members(place.annotation) if isinstance(m, type)
        )
        if not isinstance(err.get("input"), dict):
            return f"mission field '{name}' = {show(err.get('input'))}: expected a table"
        return f"mission field '{name}.kind': missing; allowed kinds: {tags}"
    if kind in ("union_tag_invalid",):
        return (
            f"mission field '{name}.kind' = {show(err['ctx']['tag'])}: "
            f"allowed kinds: {err['ctx']['expected_tags']}"
        )
    problem = _problem(err, place)
    if not place.keys:  # a whole-file check
        return f"mission: {problem}"
    if place.index is not None or kind in ("too_short", "too_long"):
        value = _value_at(data, place.path)
    else:
        value = err.get("input")
    if place.is_table() or isinstance(value, dict):
        # a check of the whole table (e.g. geofence min < max), or a table where a value goes
        return f"mission field '{name}': {problem}"
    return f"mission field '{name}' = {show(value)}: {problem}"


def describe(exc: ValidationError, data: Any) -> str:
    """The message of a schema error: one line per problem, every field named."""
    errors = exc.errors(include_url=False)
    unknown: dict[str, list[str]] = {}
    for err in errors:
        if err["type"] == "extra_forbidden":
            place = _Place(err["loc"])
            unknown.setdefault(place.section, []).append(place.keys[-1])
    lines = [_line(err, data, unknown) for err in errors]
    if len(lines) == 1:
        return lines[0]
    shown = lines[:MAX_REPORTED]
    more = len(lines) - len(shown)
    tail = [f"… and {more} more"] if more else []
    return f"{len(lines)} problems:\n" + "\n".join(f"  {line}" for line in shown + tail)
