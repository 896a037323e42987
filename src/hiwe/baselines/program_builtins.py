"""The safe builtins and the ``math`` / ``np`` modules a restricted program sees (:mod:`hiwe.baselines.interpreter`):
each wrapped so that its arguments and results stay inside the interpreter's size limits. A mixin of its
evaluator."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from hiwe.baselines.program_rules import (
    MATH_NAMES,
    NUMPY_NAMES,
    _Function,
    _Module,
)
from hiwe.errors import (
    ProgramLimitError,
    ProgramRefusedError,
    ProgramRuntimeError,
)


class _Builtins:
    """The builtins of :class:`hiwe.baselines.interpreter._Interpreter` (it provides ``_want``, ``_made``,
    ``_iterable``, ``line``, ``printed``, ``limits``)."""

    # -- the safe builtins and modules --------------------------------------------------------------------------

    def _builtins(self) -> dict[str, Any]:
        def safe(fn: Callable[..., Any], *, sized_args: bool = True) -> Callable[..., Any]:
            def wrapped(*args: Any, **kwargs: Any) -> Any:
                if sized_args:
                    for a in args:  # list(range(10**9)), sum(range(10**12)): refused before Python loops
                        if isinstance(a, range) and len(a) > self.limits.max_size:
                            raise ProgramLimitError(f"line {self.line}: range of length {len(a)} is over the size "
                                                    f"limit {self.limits.max_size}", line=self.line)
                for k in ("key",):
                    if k in kwargs and not (isinstance(kwargs[k], _Function) or getattr(kwargs[k], "_hiwe_safe",
                                                                                         False)):
                        raise ProgramRefusedError(f"line {self.line}: key= must be one of the program's functions",
                                                  line=self.line)
                return fn(*args, **kwargs)

            wrapped._hiwe_safe = True  # type: ignore[attr-defined]
            wrapped.__name__ = getattr(fn, "__name__", "builtin")
            return wrapped

        def safe_range(*args: Any) -> range:
            r = range(*args)
            if len(r) > self.limits.max_steps:
                raise ProgramLimitError(f"line {self.line}: range of length {len(r)} is longer than the step limit "
                                        f"{self.limits.max_steps}", line=self.line)
            return r

        def safe_str(x: Any = "") -> str:
            return str(x)

        def safe_print(*args: Any, **kwargs: Any) -> None:
            s = " ".join(a if isinstance(a, str) else safe_str(a) for a in args)
            self._want(len(s), "a printed line")
            self.printed.append(s)

        def as_list(fn: Callable[..., Any]) -> Callable[..., list[Any]]:
            def f(*args: Any, **kwargs: Any) -> list[Any]:
                return list(fn(*args, **kwargs))

            f.__name__ = fn.__name__
            return f

        names: dict[str, Any] = {
            "len": len, "abs": abs, "min": min, "max": max, "sum": sum, "round": round, "int": int, "float": float,
            "bool": bool, "list": list, "tuple": tuple, "dict": dict, "set": set, "sorted": sorted,
            "reversed": as_list(reversed), "enumerate": as_list(enumerate), "zip": as_list(zip), "any": any,
            "all": all,
        }
        out = {k: safe(v) for k, v in names.items()}
        out["range"] = safe(safe_range)
        out["str"] = safe(safe_str)
        out["print"] = safe(safe_print)
        out["True"], out["False"], out["None"] = True, False, None
        out["math"] = _Module("math", {n: (safe(getattr(math, n)) if callable(getattr(math, n))
                                           else getattr(math, n)) for n in MATH_NAMES})
        out["np"] = self._numpy(safe)
        return out

    def _numpy(self, safe: Callable[..., Callable[..., Any]]) -> _Module:
        def arr(x: Any) -> np.ndarray:
            a = np.asarray(x)
            if a.dtype == object or a.dtype.kind not in "biuf":
                raise ProgramRuntimeError(f"line {self.line}: arrays hold numbers only", line=self.line)
            return a.astype(float)

        def sized(shape: Any) -> None:
            dims = np.atleast_1d(np.asarray(shape, dtype=float))
            if dims.size > 8 or np.any(dims < 0):
                raise ProgramRuntimeError(f"line {self.line}: bad array shape {shape!r}", line=self.line)
            self._want(int(np.prod(dims)), "an array")

        def zeros(shape: Any) -> np.ndarray:
            sized(shape)
            return np.zeros(shape)

        def ones(shape: Any) -> np.ndarray:
            sized(shape)
            return np.ones(shape)

        def full(shape: Any, value: float) -> np.ndarray:
            sized(shape)
            return np.full(shape, float(value))

        def linspace(start: float, stop: float, num: int = 50) -> np.ndarray:
            sized(int(num))
            return np.linspace(float(start), float(stop), int(num))

        def arange(*args: float) -> np.ndarray:
            a = [float(v) for v in args]
            start, stop, step = (0.0, a[0], 1.0) if len(a) == 1 else (a[0], a[1], a[2] if len(a) > 2 else 1.0)
            if step == 0:
                raise ProgramRuntimeError(f"line {self.line}: arange step 0", line=self.line)
            sized(max(0, math.ceil((stop - start) / step)))
            return np.arange(start, stop, step)

        def wrap(fn: Callable[..., Any]) -> Callable[..., Any]:
            def f(*args: Any, **kwargs: Any) -> Any:
                args = tuple(arr(a) if isinstance(a, (list, tuple)) else a for a in args)
                shapes = [np.shape(a) for a in args if isinstance(a, np.ndarray)]
                try:  # elementwise functions broadcast: refuse an outer product past the limits before it is made
                    self._want(int(np.prod(np.broadcast_shapes(*shapes))) if shapes else 0, "an array", count=False)
                except ValueError:
                    pass
                return fn(*args, **kwargs)

            f.__name__ = getattr(fn, "__name__", "np")
            return f

        members: dict[str, Any] = {"pi": np.pi, "array": safe(arr), "asarray": safe(arr), "zeros": safe(zeros),
                                   "ones": safe(ones), "full": safe(full), "linspace": safe(linspace),
                                   "arange": safe(arange)}
        def dot(a: Any, b: Any) -> float:
            a, b = arr(a), arr(b)
            if a.ndim != 1 or b.ndim != 1:
                raise ProgramRuntimeError(f"line {self.line}: np.dot takes two vectors here", line=self.line)
            return float(np.dot(a, b))

        members["dot"] = safe(dot)
        for n in NUMPY_NAMES:
            if n not in members:
                members[n] = safe(wrap(getattr(np, n)))
        members["linalg"] = _Module("np.linalg", {"norm": safe(wrap(np.linalg.norm))})
        return _Module("np", members)

