"""Generic, strict YAML → dataclass loader.

Every key is checked against the dataclass fields (unknown keys refused by
name), every value against the field's type hint (numbers must be finite,
booleans are not numbers, lists have the element type), and the dataclass's
own ``__post_init__`` validation runs.  Every failure is a
:class:`onboard.errors.ConfigError` naming the file, the dotted key and what
was expected.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import TYPE_CHECKING, Any, TypeVar, cast

from onboard.errors import ConfigError
from onboard.settings import SettingError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = ["build"]

T = TypeVar("T", bound="DataclassInstance")


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _convert(tp: Any, value: Any, source: str, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1:
            return _convert(inner[0], value, source, path)
        raise TypeError(f"unsupported union {tp}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(source, path, f"expected one of {', '.join(map(str, args))}; got {_describe(value)}")
        return value
    if dataclasses.is_dataclass(tp):  # a field's type hint: a dataclass type, never an instance
        return build(cast("type[DataclassInstance]", tp), value, source, path)
    if origin in (list, tuple):
        if not isinstance(value, list):
            raise ConfigError(source, path, f"expected a list, got {_describe(value)}")
        elem = args[0] if args else Any
        items = [_convert(elem, v, source, _join(path, i)) for i, v in enumerate(value)]
        return items if origin is list else tuple(items)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, path, f"expected a number, got {_describe(value)}")
        if not math.isfinite(value):
            raise ConfigError(source, path, f"expected a finite number, got {value}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, path, f"expected an integer, got {_describe(value)}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, path, f"expected true or false, got {_describe(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, path, f"expected a string, got {_describe(value)}")
        return value
    if tp is Any:
        return value
    raise TypeError(f"unsupported field type {tp}")


def build(cls: type[T], data: Any, source: str, path: str = "") -> T:
    """Build dataclass ``cls`` from a YAML mapping, validating strictly."""
    if not isinstance(data, dict):
        raise ConfigError(source, path or "(top level)", f"expected a mapping, got {_describe(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(source, _join(path, str(key)), f"unknown key (known keys here: {known})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], source, _join(path, name))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(source, _join(path, name), "missing required key")
    try:
        return cls(**kwargs)
    except SettingError as exc:
        raise ConfigError(source, _join(path, exc.field), exc.message) from None
