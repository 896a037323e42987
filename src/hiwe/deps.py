"""Optional dependencies: the one place that imports them and says how to install them when they are missing.

A backend calls :func:`require` inside itself (never at module import time), so ``import hiwe`` stays light and a
missing package is a :class:`~hiwe.errors.MissingDependencyError` that prints the install command::

    torch = require("torch", extra="vlm")
"""

from __future__ import annotations

import importlib
from types import ModuleType

from hiwe.errors import MissingDependencyError


def require(module: str, extra: str, *, package: str | None = None) -> ModuleType:
    """Import ``module``; when it is not installed, raise MissingDependencyError naming the extra to install.

    Args:
        module: the module to import (``"transformers"``, ``"openai"``).
        extra: the hiwe extra that provides it (``"vlm"``, ``"llm"``).
        package: the distribution name when it differs from the module's.

    Only a missing module is translated; an error raised while importing an installed module propagates as is.
    """
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        top = module.split(".")[0]
        if e.name is not None and e.name != top and not module.startswith(e.name + "."):
            raise  # the module is installed but one of *its* imports is missing: show the real error
        raise MissingDependencyError(
            f"{package or top} is not installed; it comes with the '{extra}' extra: pip install 'hiwe[{extra}]' "
            f"(from a checkout: pip install -e '.[{extra}]')"
        ) from e
