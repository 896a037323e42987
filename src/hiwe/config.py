"""Configuration: dataclasses, from which the CLI flags and the YAML form are both derived.

One flag per field, dotted for nesting: ``--planner.backend rules``, ``--hgm.collision_filter false``; a YAML file
(``--config run.yaml``) holds the same tree (``planner: {backend: rules}``). Command-line flags override the file.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from pathlib import Path
from typing import Any

import yaml

from hiwe.errors import ConfigError

_MISSING = object()


def _resolve(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _base_type(tp: Any) -> tuple[Any, bool]:
    """(type without Optional, whether None is allowed)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return (args[0] if len(args) == 1 else str), True
    return tp, False


def _parse_bool(s: str) -> bool:
    v = s.strip().lower()
    if v in ("1", "true", "yes", "on"):
        return True
    if v in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true/false, got {s!r}")


def _converter(tp: Any):
    base, optional = _base_type(tp)

    def conv(s: str):
        if optional and s.strip().lower() in ("none", "null"):
            return None
        if base is bool:
            return _parse_bool(s)
        if typing.get_origin(base) is tuple:
            inner = typing.get_args(base)[0] if typing.get_args(base) else str
            return tuple(inner(x) for x in s.split(",") if x.strip())
        return base(s)

    conv.__name__ = getattr(base, "__name__", str(base))
    return conv


def add_arguments(parser: argparse.ArgumentParser, cls: type, prefix: str = "") -> None:
    """Add one ``--prefix.field`` flag per (nested) dataclass field; defaults are left unset (None)."""
    hints = _resolve(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        name = f"{prefix}{f.name}"
        if _is_dataclass_type(tp):
            add_arguments(parser, tp, prefix=f"{name}.")
            continue
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        doc = (f.metadata or {}).get("help", "")
        parser.add_argument(f"--{name}", dest=name, type=_converter(tp), default=None, metavar=_converter(tp).__name__,
                            help=f"{doc} (default: {default})".strip())


def _set_nested(tree: dict, dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    for k in keys[:-1]:
        tree = tree.setdefault(k, {})
    tree[keys[-1]] = value


def from_dict(cls: type, data: dict | None) -> Any:
    """Build dataclass ``cls`` from a (nested) dict; unknown keys are a ConfigError naming the valid ones."""
    data = dict(data or {})
    hints = _resolve(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"unknown option(s) {sorted(unknown)} for {cls.__name__}; valid: {sorted(names)}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        tp, v = hints[f.name], data[f.name]
        if _is_dataclass_type(tp):
            kwargs[f.name] = from_dict(tp, v)
        elif typing.get_origin(_base_type(tp)[0]) is tuple and isinstance(v, list):
            kwargs[f.name] = tuple(v)
        else:
            kwargs[f.name] = v
    return cls(**kwargs)


def from_args(cls: type, ns: argparse.Namespace, config_file: str | Path | None = None) -> Any:
    """Build ``cls`` from a YAML file (optional) overridden by the parsed flags."""
    tree: dict = {}
    if config_file:
        tree = yaml.safe_load(Path(config_file).read_text()) or {}
        if not isinstance(tree, dict):
            raise ConfigError(f"{config_file}: expected a mapping at the top level")
    field_names = _flag_names(cls)
    for name in field_names:
        v = getattr(ns, name, None)
        if v is not None:
            _set_nested(tree, name, v)
    return from_dict(cls, tree)


def _flag_names(cls: type, prefix: str = "") -> list[str]:
    hints = _resolve(cls)
    out = []
    for f in dataclasses.fields(cls):
        if _is_dataclass_type(hints[f.name]):
            out += _flag_names(hints[f.name], f"{prefix}{f.name}.")
        else:
            out.append(f"{prefix}{f.name}")
    return out


def to_dict(obj: Any) -> dict:
    """A dataclass as plain data (tuples as lists), for JSON results and YAML files."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (tuple, list)):
            return [conv(x) for x in v]
        if isinstance(v, Path):
            return str(v)
        return v

    return conv(obj)
