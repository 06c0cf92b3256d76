"""A small typed schema for TOML documents: validation with key paths, defaults, and reference docs.

Every scene-file key is declared once (:mod:`oslecs.scene_schema`) with its type, default, unit,
description and example; :func:`validate` checks a parsed document against it and collects
:class:`Problem` s (key path, message), and :func:`reference_markdown` writes the key reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

from .errors import did_you_mean

MISSING = object()


@dataclass
class Problem:
    path: str
    message: str
    line: int | None = None

    def __str__(self):
        at = f" (line {self.line})" if self.line else ""
        return f"{self.path or '<top level>'}: {self.message}{at}"


def show(value) -> str:
    """A value as the user wrote it: strings quoted, tables and lists abbreviated."""
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a table {" + ", ".join(list(value)[:4]) + ("..." if len(value) > 4 else "") + "}"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


@dataclass
class Key:
    """One key: ``check(value, path, problems) -> cleaned value`` plus what the docs show."""

    type: str
    check: Callable
    default: Any = MISSING
    doc: str = ""
    unit: str = ""
    example: str = ""
    required: bool = False


@dataclass
class Table:
    """A TOML table with declared keys; ``array=True`` for an array of tables (``[[name]]``)."""

    keys: dict
    doc: str = ""
    array: bool = False
    required: bool = False
    open_keys: Key | None = None  # other keys are accepted, checked by this, and kept in out["params"]
    entry: "Table | None" = None  # a table of user-named entries ([models.NAME]) of this Table
    extra: Callable | None = None  # cross-key check(cleaned, path, problems)
    default: Any = field(default=MISSING)
    into: Callable | None = None  # the validated table becomes into(**cleaned), a typed scene object


def _join(path, key):
    return f"{path}.{key}" if path else str(key)


def validate(doc: dict, table: Table, path: str = "", problems: list | None = None):
    """Cleaned copy of ``doc`` with defaults filled in; problems are appended to ``problems``."""
    problems = [] if problems is None else problems
    if not isinstance(doc, dict):
        problems.append(Problem(path, f"expected a table, got {show(doc)}"))
        return None
    if table.entry is not None:  # a table of named entries
        return {name: validate(value, table.entry, _join(path, name), problems) for name, value in doc.items()}
    out = {"params": {}} if table.open_keys is not None else {}
    before = len(problems)
    for key, value in doc.items():
        spec = table.keys.get(key)
        if spec is None and table.open_keys is not None:
            out["params"][key] = table.open_keys.check(value, _join(path, key), problems)
            continue
        if spec is None:
            hint = did_you_mean(key, table.keys) or f"; known keys: {', '.join(table.keys)}"
            problems.append(Problem(_join(path, key), f"unknown key{hint}"))
            continue
        out[key] = _check(spec, value, _join(path, key), problems)
    for key, spec in table.keys.items():
        if key in out:
            continue
        if getattr(spec, "required", False):
            problems.append(Problem(_join(path, key), "missing required key"))
        elif isinstance(spec, Table):
            if spec.default is None:  # an optional table: None when left out
                out[key] = None
            elif spec.array:
                out[key] = []
            elif spec.entry is not None:
                out[key] = {}
            else:
                out[key] = validate({}, spec, _join(path, key), problems)
        elif spec.default is not MISSING:
            out[key] = spec.default
        else:
            out[key] = None
    if table.extra is not None and len(problems) == before:  # checks across keys need sound keys
        table.extra(out, path, problems)
    return table.into(**out) if table.into is not None else out


def _check(spec, value, path, problems):
    if isinstance(spec, Table):
        if spec.array:
            if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
                problems.append(Problem(path, f"expected an array of tables ([[{path.split('.')[-1]}]]), "
                                              f"got {show(value)}"))
                return []
            return [validate(v, spec, f"{path}[{i}]", problems) for i, v in enumerate(value)]
        return validate(value, spec, path, problems)
    return spec.check(value, path, problems)


# -- key types ---------------------------------------------------------------------------------

def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def number(default=MISSING, *, doc="", unit="", example="", low=None, high=None, required=False,
           integer=False, positive=False) -> Key:
    """A number (``integer``: a whole one) in ``low..high``; ``positive``: above 0."""
    kind = "integer" if integer else "number"

    def check(v, path, problems):
        if not _is_number(v) or (integer and not isinstance(v, int)):
            problems.append(Problem(path, f"expected {'an integer' if integer else 'a number'}, got {show(v)}"))
            return default if default is not MISSING else None
        if positive and v <= 0:
            problems.append(Problem(path, f"expected a positive number, got {show(v)}"))
        if low is not None and v < low or high is not None and v > high:
            rng = f"between {low} and {high}" if low is not None and high is not None else (
                f">= {low}" if low is not None else f"<= {high}")
            problems.append(Problem(path, f"expected {'an integer' if integer else 'a number'} {rng}, got {show(v)}"))
        return v

    if positive:
        rng = " (> 0)"
    elif low is not None and high is not None:
        rng = f" ({low}..{high})"
    elif low is not None:
        rng = f" (>= {low})"
    else:
        rng = f" (<= {high})" if high is not None else ""
    return Key(kind + rng, check, default, doc, unit, example, required)


def string(default=MISSING, *, doc="", example="", choices=None, required=False) -> Key:
    def check(v, path, problems):
        if not isinstance(v, str):
            problems.append(Problem(path, f"expected a string, got {show(v)}"))
            return default if default is not MISSING else None
        if choices is not None and v not in choices:
            problems.append(Problem(path, f"expected one of {', '.join(map(show, choices))}, got {show(v)}"
                                          f"{did_you_mean(v, choices, 0.5)}"))
        return v

    kind = "one of " + ", ".join(f'"{c}"' for c in choices) if choices else "string"
    return Key(kind, check, default, doc, "", example, required)


def boolean(default=MISSING, *, doc="", example="") -> Key:
    def check(v, path, problems):
        if not isinstance(v, bool):
            problems.append(Problem(path, f"expected true or false, got {show(v)}"))
            return default
        return v

    return Key("boolean", check, default, doc, "", example)


def vector(size, default=MISSING, *, doc="", unit="", example="", low=None, high=None, required=False,
           sizes=None) -> Key:
    sizes = sizes or (size,)

    def check(v, path, problems):
        if not isinstance(v, list) or len(v) not in sizes or not all(_is_number(x) for x in v):
            want = " or ".join(str(s) for s in sizes)
            problems.append(Problem(path, f"expected a list of {want} numbers, got {show(v)}"))
            return default if default is not MISSING else None
        if (low is not None and min(v) < low) or (high is not None and max(v) > high):
            problems.append(Problem(path, f"expected numbers between {low} and {high}, got {show(v)}"))
        return [float(x) for x in v]

    return Key(f"list of {' or '.join(map(str, sizes))} numbers", check, default, doc, unit, example, required)


def list_of(item: Key, *, default=MISSING, doc="", unit="", example="", min_length=0) -> Key:
    def check(v, path, problems):
        if not isinstance(v, list):
            problems.append(Problem(path, f"expected a list, got {show(v)}"))
            return default if default is not MISSING else []
        if len(v) < min_length:
            problems.append(Problem(path, f"expected at least {min_length} items, got {len(v)}"))
        return [item.check(x, f"{path}[{i}]", problems) for i, x in enumerate(v)]

    return Key(f"list of {item.type}", check, default, doc, unit or item.unit, example)


def custom(type_name: str, check: Callable, default=MISSING, *, doc="", unit="", example="", required=False) -> Key:
    return Key(type_name, check, default, doc, unit, example, required)


# -- reference documentation ---------------------------------------------------------------------

def _default_text(spec):
    if isinstance(spec, Table) or spec.default is MISSING or spec.default is None:
        return "required" if getattr(spec, "required", False) else "-"
    d = spec.default
    if isinstance(d, bool):
        return "true" if d else "false"
    if isinstance(d, str):
        return f'"{d}"'
    return str(d)


def reference_markdown(table: Table, title: str) -> str:
    """Markdown reference of every key: type, default, unit, description, example."""
    lines = [f"# {title}", ""]

    def walk(t: Table, path: str, header: str):
        entry = t.entry
        if entry is not None:
            walk(entry, f"{path}.NAME", f"[{path}.NAME]")
            return
        lines.extend([f"## `{header}`", ""])
        if t.doc:
            lines.extend([t.doc, ""])
        lines.append("| key | type | default | unit | description | example |")
        lines.append("| --- | --- | --- | --- | --- | --- |")
        subtables = []
        for key, spec in t.keys.items():
            if isinstance(spec, Table):
                subtables.append((key, spec))
                kind = "array of tables" if spec.array else "table"
                lines.append(f"| `{key}` | {kind} | {'required' if spec.required else '-'} | | see below | |")
                continue
            example = f"`{spec.example}`" if spec.example else ""
            lines.append(f"| `{key}` | {spec.type} | {_default_text(spec)} | {spec.unit} | {spec.doc} | {example} |")
        lines.append("")
        for key, spec in subtables:
            sub = _join(path, key)
            walk(spec, sub, f"[[{sub}]]" if spec.array else f"[{sub}]")

    for key, spec in table.keys.items():
        if isinstance(spec, Table):
            walk(spec, key, f"[[{key}]]" if spec.array else f"[{key}]")
    return "\n".join(lines).rstrip() + "\n"
