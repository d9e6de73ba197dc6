"""Typed, validated settings: dataclasses in, YAML out.

A package describes its settings as (nested) dataclasses whose defaults document the system and
whose `__post_init__` rejects bad values. `load_config` reads a YAML file onto the defaults and
refuses unknown keys and wrong types with a message naming the key; nothing is silently fixed.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from datasets.errors import ConfigError

C = TypeVar("C")
# YAML 1.1 (PyYAML) reads 1e-4 as a string: it wants a dot in the mantissa, YAML 1.2 does not.
_EXPONENT_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def _coerce(value: Any, hint: Any, key: str) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ConfigError(f"setting '{key}' must be a mapping")
        return from_dict(hint, value, prefix=f"{key}.")
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(value, inner[0], key)
    if hint in (tuple, list):  # a bare annotation: the container, its entries as read
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"setting '{key}' must be a list")
        return hint(value)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"setting '{key}' must be a list")
        args = typing.get_args(hint)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"setting '{key}' must have {len(args)} entries, got {len(value)}")
            return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        elem = args[0] if args else Any
        out = [_coerce(v, elem, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if hint is float:
        if isinstance(value, str) and _EXPONENT_FLOAT.fullmatch(value.strip()):
            value = float(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"setting '{key}' must be a number, got {value!r}")
        # An integer beyond a float's range counts as infinite (float() would raise OverflowError).
        number = float(value) if isinstance(value, float) or abs(value) < 1e308 else math.inf
        # YAML's .inf and .nan: no setting means 'unbounded' by them, and most checks (x > 0) let inf through.
        if not math.isfinite(number):
            shown = value if isinstance(value, float) else f"an integer of {len(str(abs(value)))} digits"
            raise ConfigError(f"setting '{key}' must be a finite number, got {shown}")
        return number
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"setting '{key}' must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"setting '{key}' must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"setting '{key}' must be a string, got {value!r}")
        return value
    return value


def from_dict(cls: type[C], data: dict, prefix: str = "") -> C:
    """Build the dataclass `cls` from a mapping, starting from its defaults."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"unknown setting '{prefix}{unknown[0]}' (known: {', '.join(sorted(names))})")
    kwargs = {k: _coerce(v, hints[k], prefix + k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{prefix.rstrip('.') or cls.__name__}: {exc}") from None


def to_dict(config: Any) -> dict:
    """Plain-YAML-friendly dict of a config dataclass (tuples become lists)."""

    def plain(v):
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        return v

    return plain(dataclasses.asdict(config))


def dump_yaml(config: Any) -> str:
    return yaml.safe_dump(to_dict(config), sort_keys=False)


def read_settings(path: str | Path) -> dict:
    """The mapping of settings in the YAML file at `path`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {path} is not valid YAML: {str(exc).splitlines()[0]}") from None
    if data is None:  # a failed dump or a wrong file: the defaults would run without a word
        raise ConfigError(f"config file {path} holds no settings (it is empty or all comments): "
                          "leave --config out to run the defaults")
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping of settings")
    return data


def load_config(cls: type[C], path: str | Path | None) -> C:
    """The defaults of `cls`, overridden by the YAML file at `path` when given."""
    return cls() if path is None else from_dict(cls, read_settings(path))


def require(condition: bool, message: str) -> None:
    """For `__post_init__`: reject a bad value with a message naming it."""
    if not condition:
        raise ValueError(message)
