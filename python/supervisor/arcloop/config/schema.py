"""One way to read every YAML config: dataclasses are the schema.

Each field carries a one-line description in ``metadata["doc"]`` (shown by
``arcloop config schema``) and optionally ``metadata["choices"]`` or
``metadata["min"]``/``["max"]``. Errors name the file and the dotted key and say
what was expected; unknown keys are errors, so a typo never goes unnoticed.
Precedence is default < file < command line (``override``).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A config file or value that does not match the schema."""


def field(default: Any = dataclasses.MISSING, *, doc: str, default_factory: Any = dataclasses.MISSING,
          choices: tuple | None = None, min: float | None = None, max: float | None = None) -> Any:
    """A dataclass field with its description and optional constraints."""
    meta = {"doc": doc, "choices": choices, "min": min, "max": max}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (list, tuple):
        args = typing.get_args(tp)
        return f"list of {_type_name(args[0])}" if args else "list"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "null"
    if dataclasses.is_dataclass(tp):
        return "mapping"
    return getattr(tp, "__name__", str(tp))


def _convert(tp: Any, value: Any, where: str, source: str) -> Any:
    def fail(expected: str | None = None) -> typing.NoReturn:
        raise ConfigError(f"{source}: {where}: expected {expected or _type_name(tp)}, got {value!r}")

    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(a, value, where, source)
            except ConfigError:
                continue
        fail()
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            fail("a mapping")
        return _build(tp, value, where, source)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            fail()
        (item_tp,) = typing.get_args(tp)[:1] or (Any,)
        items = [_convert(item_tp, v, f"{where}[{i}]", source) for i, v in enumerate(value)]
        return items if origin is list else tuple(items)
    if origin is dict:
        if not isinstance(value, dict):
            fail("a mapping")
        _, val_tp = typing.get_args(tp)
        return {str(k): _convert(val_tp, v, f"{where}.{k}", source) for k, v in value.items()}
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            fail("true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail("an integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            fail("a finite number")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            fail("a string")
        return value
    if isinstance(value, tp):
        return value
    fail()


def _build(cls: type[T], data: dict, where: str, source: str) -> T:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(f"{source}: {prefix}{unknown[0]}: unknown key (expected one of: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, f in fields.items():
        key = f"{where}.{name}" if where else name
        if name in data:
            value = _convert(hints[name], data[name], key, source)
        elif f.default is not dataclasses.MISSING:
            value = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            value = f.default_factory()  # type: ignore[misc]
        else:
            raise ConfigError(f"{source}: {key}: required key is missing ({f.metadata.get('doc', '')})")
        meta = f.metadata
        if meta.get("choices") and value is not None and value not in meta["choices"]:
            raise ConfigError(f"{source}: {key}: expected one of {list(meta['choices'])}, got {value!r}")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if meta.get("min") is not None and value < meta["min"]:
                raise ConfigError(f"{source}: {key}: must be >= {meta['min']}, got {value!r}")
            if meta.get("max") is not None and value > meta["max"]:
                raise ConfigError(f"{source}: {key}: must be <= {meta['max']}, got {value!r}")
        kwargs[name] = value
    obj = cls(**kwargs)
    check = getattr(obj, "validate", None)
    if check is not None:
        try:
            check()
        except ConfigError as e:
            raise ConfigError(f"{source}: {where + '.' if where else ''}{e}") from None
    return obj


def from_mapping(cls: type[T], data: dict, source: str = "<config>") -> T:
    """Builds ``cls`` from a plain mapping, validating every key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping at the top level, got {type(data).__name__}")
    return _build(cls, data, "", source)


def read_yaml(path: str | Path) -> dict:
    """Reads a YAML mapping; errors name the file (and the line for syntax errors)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"{p}: cannot read: {e.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}:{line} invalid YAML: {getattr(e, 'problem', e)}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def load(cls: type[T], path: str | Path, override: dict | None = None) -> T:
    """Loads ``cls`` from a YAML file, then applies ``override`` (dotted keys -> values)."""
    data = read_yaml(path)
    for dotted, value in (override or {}).items():
        node = data
        parts = dotted.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return from_mapping(cls, data, str(path))


def to_dict(obj: Any) -> Any:
    """The config as plain data (for JSON, the daemon and the build store)."""
    return dataclasses.asdict(obj) if dataclasses.is_dataclass(obj) else obj


def digest(obj: Any) -> str:
    """A stable sha256 of a config's content (sorted JSON of its resolved values)."""
    text = json.dumps(to_dict(obj), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def describe(cls: type, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(key, type, default, description) rows for every field, nested sections included."""
    rows = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}{f.name}"
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            rows.append((key, "section", "", f.metadata.get("doc", "")))
            rows.extend(describe(tp, key + "."))
            continue
        if f.default is not dataclasses.MISSING:
            default = repr(f.default)
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = repr(f.default_factory())  # type: ignore[misc]
        else:
            default = "(required)"
        doc = f.metadata.get("doc", "")
        if f.metadata.get("choices"):
            doc += f" One of {list(f.metadata['choices'])}."
        rows.append((key, _type_name(tp), default, doc))
    return rows
