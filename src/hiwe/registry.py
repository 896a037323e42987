"""One registration mechanism for every extension point (tasks, pointers, planners, grasp generators, ...).

A :class:`Registry` maps a name to ``"module:attribute"``; the module is imported only when the name is first
used, so ``import hiwe`` stays light and an optional dependency is needed only by the backend that uses it.
Third-party code registers the same way::

    from hiwe.perception import POINTERS
    POINTERS.add("mine", "my_package.pointer:MyPointer")
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any

from hiwe.errors import ConfigError, UnknownNameError


class Registry:
    """Name -> lazily imported object.

    Args:
        kind: what is registered, for error messages ("task", "pointer", ...).
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._targets: dict[str, str | Any] = {}

    def add(self, name: str, target: str | Any) -> None:
        """Register ``target`` (an object, or a ``"module:attribute"`` string) under ``name``."""
        known = self._targets.get(name)
        if known is not None and known != target and _target_name(known) != _target_name(target):
            raise ConfigError(f"{self.kind} name {name!r} is already registered to {_target_name(known)}; "
                              f"cannot register {_target_name(target)}")
        self._targets[name] = target

    def register(self, name: str):
        """Decorator form of :meth:`add`."""

        def deco(obj):
            self.add(name, obj)
            return obj

        return deco

    def names(self) -> list[str]:
        """Registered names, sorted."""
        return sorted(self._targets)

    def __contains__(self, name: str) -> bool:
        return name in self._targets

    def get(self, name: str) -> Any:
        """The object registered under ``name`` (importing its module); UnknownNameError lists valid names."""
        if name not in self._targets:
            raise UnknownNameError(self.kind, name, self.names())
        target = self._targets[name]
        if isinstance(target, str):
            module, _, attr = target.partition(":")
            target = getattr(importlib.import_module(module), attr)
            self._targets[name] = target
        return target

    def make(self, name: str, *args: Any, **kwargs: Any) -> Any:
        """Construct the object registered under ``name``.

        Raises:
            UnknownNameError: unknown name (the message lists the valid ones).
            ConfigError: an option the constructor does not take (the message lists those it takes).
        """
        cls = self.get(name)
        try:
            sig = inspect.signature(cls)
        except (TypeError, ValueError):
            return cls(*args, **kwargs)
        try:
            sig.bind(*args, **kwargs)
        except TypeError as e:
            kinds = (inspect.Parameter.KEYWORD_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
            accepted = [p for p, v in sig.parameters.items() if v.kind in kinds]
            raise ConfigError(f"{self.kind} {name!r}: {e}; its options are: {', '.join(accepted) or 'none'}") from None
        return cls(*args, **kwargs)


def _target_name(target: str | Any) -> str:
    if isinstance(target, str):
        return target
    return f"{getattr(target, '__module__', '?')}:{getattr(target, '__qualname__', repr(target))}"
