"""Generic YAML -> typed dataclass loader with validation.

Every config section is a (frozen) dataclass. Field types drive the checks; numeric ranges and
choices come from field metadata built with :func:`spec`. A section may define ``validate(self)``
for cross-field rules and raise :class:`ConfigError` with a key relative to the section.

Errors name the source (the YAML file, or the ``--set`` override that supplied the value), the
dotted key path and what was expected, in one line.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

import yaml

from agv_runtime.textfile import TextFileError, read_text, yaml_error_line


class ConfigError(ValueError):
    """A configuration problem, already formatted as one line for the user."""

    def __init__(self, key: str, message: str, source: str | None = None):
        self.key = key
        self.detail = message
        self.source = source
        prefix = f"{source}: " if source else ""
        keypart = f"{key}: " if key else ""
        super().__init__(f"{prefix}{keypart}{message}")


def spec(
    default: Any = dataclasses.MISSING,
    *,
    default_factory: Any = dataclasses.MISSING,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    length: int | None = None,
    doc: str = "",
) -> Any:
    """A dataclass field with range metadata (inclusive ``ge``/``le``, exclusive ``gt``/``lt``)."""
    meta = {"ge": ge, "gt": gt, "le": le, "lt": lt, "length": length, "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _describe(tp: Any) -> str:
    origin = get_origin(tp)
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join("null" if a is type(None) else _describe(a) for a in get_args(tp))
    if origin in (list, tuple):
        args = get_args(tp)
        inner = _describe(args[0]) if args else "values"
        return f"a list of {inner.removeprefix('a ').removeprefix('an ')}s"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return str(tp)


def _range_text(meta: typing.Mapping[str, Any]) -> str:
    parts = []
    for key, op in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
        if meta.get(key) is not None:
            parts.append(f"{op} {meta[key]}")
    return " and ".join(parts)


def _convert(value: Any, tp: Any, key: str, meta: typing.Mapping[str, Any]) -> Any:
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, key, meta)
            except ConfigError as exc:
                errors.append(exc)
        raise ConfigError(key, f"expected {_describe(tp)}, got {value!r}")
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(key, f"expected {_describe(tp)}, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"expected an integer, got {value!r}")
        _check_range(float(value), key, meta)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(key, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(key, f"expected a finite number, got {value!r}")
        _check_range(value, key, meta)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"expected a string, got {value!r}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(key, f"expected {_describe(tp)}, got {value!r}")
        args = get_args(tp)
        length = meta.get("length")
        if origin is tuple and args and args[-1] is not Ellipsis:
            length = len(args)
        if length is not None and len(value) != length:
            raise ConfigError(key, f"expected a list of {length} values, got {len(value)}")
        out = []
        for n, item in enumerate(value):
            item_tp = args[0] if (origin is list or (args and args[-1] is Ellipsis)) else args[n]
            out.append(_convert(item, item_tp, f"{key}[{n}]", meta))
        return tuple(out) if origin is tuple else out
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return build_section(tp, value, key)
    if tp is Any:
        return value
    raise ConfigError(key, f"unsupported type {tp!r} in the schema")


def _check_range(value: float, key: str, meta: typing.Mapping[str, Any]) -> None:
    ok = True
    if meta.get("ge") is not None and not value >= meta["ge"]:
        ok = False
    if meta.get("gt") is not None and not value > meta["gt"]:
        ok = False
    if meta.get("le") is not None and not value <= meta["le"]:
        ok = False
    if meta.get("lt") is not None and not value < meta["lt"]:
        ok = False
    if not ok:
        raise ConfigError(key, f"expected a number {_range_text(meta)}, got {value!r}")


def build_section(cls: type, raw: Any, prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a raw mapping; missing keys take the defaults."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(prefix, f"expected a mapping, got {raw!r}")
    hints = typing.get_type_hints(cls)
    # A field may carry metadata {"yaml": name} when its YAML key is a Python keyword.
    fields = {f.metadata.get("yaml", f.name): f for f in dataclasses.fields(cls)
              if f.init and not f.metadata.get("internal")}
    for name in raw:
        if name not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(_join(prefix, str(name)), f"unknown key (known keys here: {known})")
    kwargs = {}
    for name, f in fields.items():
        key = _join(prefix, name)
        if name in raw:
            kwargs[f.name] = _convert(raw[name], hints[f.name], key, f.metadata)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(key, "required key is missing")
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if validate is not None:
        try:
            validate()
        except ConfigError as exc:
            raise ConfigError(_join(prefix, exc.key), exc.detail) from None
    return obj


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix and name else (prefix or name)


def parse_override(text: str) -> tuple[str, Any]:
    """Split ``dotted.key=value``; the value is parsed as YAML."""
    if "=" not in text:
        raise ConfigError("", f"expected dotted.key=value, got {text!r}", source="--set")
    key, _, value_text = text.partition("=")
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError("", f"bad key in {text!r}", source="--set")
    try:
        value = yaml.safe_load(value_text) if value_text.strip() else None
    except yaml.YAMLError as exc:
        why = yaml_error_line(exc).removeprefix("invalid YAML").lstrip(": ")
        raise ConfigError(key, f"value {value_text!r} is not valid YAML ({why})", source="--set") from None
    return key, value


def apply_override(raw: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    node = raw
    for n, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = {}
            node[part] = child
        if not isinstance(child, dict):
            raise ConfigError(".".join(parts[: n + 1]), "is not a mapping", source="--set")
        node = child
    node[parts[-1]] = value


def load_yaml_file(path: Path) -> dict:
    try:
        text = read_text(path, "config file")
    except TextFileError as exc:
        raise ConfigError("", str(exc), source=str(path)) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError("", yaml_error_line(exc), source=str(path)) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError("", "the top level must be a mapping", source=str(path))
    return data


def load(cls: type, path: str | Path | None = None, overrides: typing.Sequence[str] = ()) -> Any:
    """Load the root config dataclass ``cls`` from an optional file plus ``--set`` overrides."""
    raw: dict = load_yaml_file(Path(path)) if path is not None else {}
    set_keys: dict[str, str] = {}
    for text in overrides:
        key, value = parse_override(text)
        apply_override(raw, key, value)
        set_keys[key] = text
    try:
        return build_section(cls, raw)
    except ConfigError as exc:
        source = str(path) if path is not None else "defaults"
        for key, text in set_keys.items():
            if exc.key == key or exc.key.startswith(key + ".") or exc.key.startswith(key + "[") or key.startswith(exc.key + "."):
                source = f"--set {text}"
                break
        raise ConfigError(exc.key, exc.detail, source=source) from None
