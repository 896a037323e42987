"""A restricted interpreter for the programs a language model writes (the Code-as-Policies and VoxPoser baselines).

The program is parsed with :mod:`ast` and *walked* by this module: it is never compiled, never given to ``exec`` or
``eval``, and no Python object reaches it unless this module hands it over. What it may use:

- **syntax**: assignments (also to subscripts and tuples), ``+=``-style updates, ``if``/``elif``/``else``, ``for``
  and ``while`` loops with ``break``/``continue``, functions defined with ``def`` (positional parameters with
  defaults, keyword arguments at the call, ``return``), list / set / dict comprehensions and generator expressions
  (evaluated eagerly), f-strings, literals, arithmetic, comparisons, ``and``/``or``/``not``, conditional
  expressions, subscripts and slices. Everything else (``import``, ``class``, ``lambda``, ``with``, ``try``,
  ``raise``, ``global``, ``del``, ``yield``, ``async``, starred arguments, the walrus) is refused before anything
  runs, with the line.
- **names**: the primitives the caller passes, the safe builtins below, the modules ``math`` and ``np`` (a fixed
  set of their functions, see :data:`MATH_NAMES` and :data:`NUMPY_NAMES`), and the program's own variables. A
  name that begins with an underscore (``__class__``, ``__builtins__``, ``_x``) is refused wherever it appears.
- **attributes**: only the functions of those two modules, a fixed set of methods of ``list``, ``dict``, ``str``,
  ``set``, ``tuple`` and float arrays (:data:`METHODS`), called at once, and an array's ``shape`` / ``size`` /
  ``ndim``. No other attribute is read, so no object's internals can be walked.
- **calls**: a primitive, a safe builtin (``len``, ``range``, ``abs``, ``min``, ``max``, ``sum``, ``round``, ``int``,
  ``float``, ``str``, ``bool``, ``list``, ``tuple``, ``dict``, ``set``, ``sorted``, ``reversed``, ``enumerate``,
  ``zip``, ``any``, ``all``, ``print``), an allowed module function or method, or a function the program defined.
  Anything else is refused.

Limits (:class:`InterpreterLimits`, all configurable): evaluation steps (one per node evaluated), wall time, the
length of any one value (list, string, dict, array elements), the total length of every value the program
creates (an allocation budget, so a loop building many large lists stops too), the bit length of integers, and the
call depth. Sizes are checked *before* a large value is made where Python would make it in one go
(``[0] * n``, ``list(range(n))``, ``"x".join``, ``np.zeros(n)``, broadcasting arrays, ``2 ** n``, ``1 << n``).

Every refusal and limit is a typed :class:`~hiwe.errors.ProgramError` carrying the program's line; a Python error
inside the program (``1 / 0``, a missing key) is a :class:`~hiwe.errors.ProgramRuntimeError`; a primitive's own
:class:`~hiwe.errors.HiWEError` passes through (a :class:`~hiwe.errors.ProgramError` without a line is said again
with the program's line).
"""

from __future__ import annotations

import ast
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from hiwe.baselines.program_builtins import _Builtins
from hiwe.baselines.program_exprs import _Expressions
from hiwe.baselines.program_rules import (
    _SIZED,
    MATH_NAMES,
    METHODS,
    NUMPY_NAMES,
    InterpreterLimits,
    ProgramResult,
    _as_load,
    _Break,
    _Continue,
    _describe,
    _Frame,
    _Function,
    _Return,
    check_program,
)
from hiwe.errors import (
    ConfigError,
    HiWEError,
    ProgramLimitError,
    ProgramRefusedError,
    ProgramRuntimeError,
)

__all__ = ["InterpreterLimits", "ProgramResult", "check_program", "run_program", "METHODS", "MATH_NAMES",
           "NUMPY_NAMES"]


def run_program(
    source: str,
    primitives: Mapping[str, Callable[..., Any]] | None = None,
    *,
    limits: InterpreterLimits | None = None,
    variables: Mapping[str, Any] | None = None,
) -> ProgramResult:
    """Check and run ``source`` in the restricted interpreter (see the module docstring).

    Args:
        source: the program text (Python syntax).
        primitives: the functions the program may call by name (perception queries, actions); their names must not
            begin with an underscore.
        limits: the run's bounds (defaults: :class:`InterpreterLimits`).
        variables: values the program starts with (plain data: numbers, strings, lists, dicts, float arrays).

    Returns:
        The program's top-level variables, the steps and time used, and what it printed.

    Raises:
        ProgramSyntaxError, ProgramRefusedError: before anything runs.
        ProgramLimitError: a limit was reached (the run stops there).
        ProgramRuntimeError: a Python error inside the program.
        HiWEError: a primitive's own error, unchanged.
    """
    limits = limits or InterpreterLimits()
    tree = check_program(source, limits)
    interp = _Interpreter(limits, dict(primitives or {}), dict(variables or {}))
    return interp.run(tree)


class _Interpreter(_Expressions, _Builtins):
    def __init__(self, limits: InterpreterLimits, primitives: dict[str, Callable[..., Any]],
                 variables: dict[str, Any]) -> None:
        for name in [*primitives, *variables]:
            if not isinstance(name, str) or not name.isidentifier() or name.startswith("_"):
                raise ConfigError(f"primitive / variable name {name!r} must be an identifier not beginning with '_'")
        self.limits = limits
        self.steps = 0
        self.allocated = 0
        self.depth = 0
        self.line: int | None = None
        self.printed: list[str] = []
        self.t0 = time.perf_counter()
        self.primitives = primitives
        self.builtins = self._builtins()
        self.globals = _Frame()
        self.globals.vars.update(variables)

    # -- bookkeeping --------------------------------------------------------------------------------------------

    def _tick(self, node: ast.AST) -> None:
        self.steps += 1
        line = getattr(node, "lineno", None)
        if line is not None:
            self.line = line
        if self.steps > self.limits.max_steps:
            raise ProgramLimitError(f"line {self.line}: the program ran past {self.limits.max_steps} evaluation "
                                    f"steps (an endless loop?)", line=self.line)
        if self.steps % 64 == 0:
            self._check_time()

    def _check_time(self) -> None:
        if time.perf_counter() - self.t0 > self.limits.max_time_s:
            raise ProgramLimitError(f"line {self.line}: the program ran past its time limit of "
                                    f"{self.limits.max_time_s:g} s", line=self.line)

    def _want(self, n: int, what: str = "a value", *, count: bool = True) -> None:
        """Refuse making ``what`` of length ``n`` past the size limits; ``count``: add it to the allocation budget
        (else only check that it would fit)."""
        if n > self.limits.max_size:
            raise ProgramLimitError(f"line {self.line}: {what} of length {n} is over the size limit "
                                    f"{self.limits.max_size}", line=self.line)
        if count:
            self.allocated += n
        if self.allocated + (0 if count else n) > self.limits.max_allocated:
            raise ProgramLimitError(f"line {self.line}: the program created more than {self.limits.max_allocated} "
                                    f"elements in all (memory limit)", line=self.line)

    def _made(self, value: Any) -> Any:
        """Check a value just made (a list, string, array...) against the size limits."""
        if isinstance(value, _SIZED) and not isinstance(value, range):
            self._want(int(value.size) if isinstance(value, np.ndarray) else len(value))
        elif isinstance(value, int) and not isinstance(value, bool):
            self._int_ok(value)
        return value

    def _int_ok(self, v: int) -> None:
        if v.bit_length() > self.limits.max_int_bits:
            raise ProgramLimitError(f"line {self.line}: an integer of more than {self.limits.max_int_bits} bits",
                                    line=self.line)

    def _len_of(self, x: Any) -> int | None:
        if isinstance(x, np.ndarray):
            return int(x.size)
        return len(x) if isinstance(x, _SIZED) else None

    def _iterable(self, x: Any) -> Any:
        """``x`` when a program may iterate it (a sized value within the size limit), else an error."""
        if not isinstance(x, _SIZED):
            raise ProgramRuntimeError(f"line {self.line}: {type(x).__name__} is not iterable", line=self.line)
        n = self._len_of(x)
        if isinstance(x, range) and n is not None and n > self.limits.max_steps:
            raise ProgramLimitError(f"line {self.line}: range of length {n} is longer than the step limit "
                                    f"{self.limits.max_steps}", line=self.line)
        return x

    # -- running ------------------------------------------------------------------------------------------------

    def run(self, tree: ast.Module) -> ProgramResult:
        try:
            self._block(tree.body, self.globals)
        except (_Break, _Continue):
            raise ProgramRefusedError(f"line {self.line}: break / continue outside a loop", line=self.line) from None
        except _Return:
            raise ProgramRefusedError(f"line {self.line}: return outside a function", line=self.line) from None
        except RecursionError:
            raise ProgramLimitError(f"line {self.line}: the program nests too deeply", line=self.line) from None
        except MemoryError:
            raise ProgramLimitError(f"line {self.line}: the program ran out of memory", line=self.line) from None
        ns = {k: v for k, v in self.globals.vars.items() if not isinstance(v, _Function)}
        return ProgramResult(ns, self.steps, time.perf_counter() - self.t0, self.printed)

    def _block(self, body: list[ast.stmt], frame: _Frame) -> None:
        for st in body:
            self._stmt(st, frame)

    def _stmt(self, node: ast.stmt, frame: _Frame) -> None:
        self._tick(node)
        try:
            self._stmt_inner(node, frame)
        except (HiWEError, _Return, _Break, _Continue, RecursionError, MemoryError):
            raise
        except Exception as e:  # a Python error inside the program (1/0, a missing key, a bad argument)
            line = getattr(node, "lineno", self.line)
            raise ProgramRuntimeError(f"line {self.line or line}: {type(e).__name__}: {e}",
                                      line=self.line or line) from None

    def _loop_body(self, node: ast.For | ast.While, frame: _Frame) -> bool:
        """Run a loop's body once; True when it ended with ``break``."""
        try:
            self._block(node.body, frame)
        except _Break:
            return True
        except _Continue:
            pass
        return False

    def _stmt_inner(self, node: ast.stmt, frame: _Frame) -> None:
        if isinstance(node, ast.Expr):
            self._eval(node.value, frame)
        elif isinstance(node, ast.Assign):
            value = self._eval(node.value, frame)
            for target in node.targets:
                self._assign(target, value, frame)
        elif isinstance(node, ast.AugAssign):
            current = self._eval(_as_load(node.target), frame)
            self._assign(node.target, self._binop(node.op, current, self._eval(node.value, frame)), frame)
        elif isinstance(node, ast.If):
            self._block(node.body if self._truth(self._eval(node.test, frame)) else node.orelse, frame)
        elif isinstance(node, ast.For):
            broke = False
            seq = self._iterable(self._eval(node.iter, frame))
            for item in (seq if isinstance(seq, range) else list(seq)):
                self._tick(node)
                self._assign(node.target, item, frame)
                if self._loop_body(node, frame):
                    broke = True
                    break
            if not broke:
                self._block(node.orelse, frame)
        elif isinstance(node, ast.While):
            broke = False
            while self._truth(self._eval(node.test, frame)):
                self._tick(node)
                if self._loop_body(node, frame):
                    broke = True
                    break
            if not broke:
                self._block(node.orelse, frame)
        elif isinstance(node, ast.Break):
            raise _Break
        elif isinstance(node, ast.Continue):
            raise _Continue
        elif isinstance(node, ast.Pass):
            pass
        elif isinstance(node, ast.Return):
            raise _Return(None if node.value is None else self._eval(node.value, frame))
        elif isinstance(node, ast.FunctionDef):
            defaults = [self._eval(d, frame) for d in node.args.defaults]
            frame.vars[node.name] = _Function(self, node, defaults, frame)
        else:  # pragma: no cover - check_program refused it
            raise ProgramRefusedError(f"line {node.lineno}: {_describe(node)} is not allowed", line=node.lineno)

    def _truth(self, v: Any) -> bool:
        if isinstance(v, np.ndarray) and v.size != 1:
            raise ProgramRuntimeError(f"line {self.line}: the truth value of an array of {v.size} elements is "
                                      f"ambiguous (use np.any / np.all)", line=self.line)
        return bool(v)

    def _assign(self, target: ast.expr, value: Any, frame: _Frame) -> None:
        if isinstance(target, ast.Name):
            frame.vars[target.id] = value
        elif isinstance(target, (ast.Tuple, ast.List)):
            items = list(self._iterable(value))
            if len(items) != len(target.elts):
                raise ProgramRuntimeError(f"line {self.line}: cannot unpack {len(items)} values into "
                                          f"{len(target.elts)} names", line=self.line)
            for t, v in zip(target.elts, items):
                self._assign(t, v, frame)
        elif isinstance(target, ast.Subscript):
            container = self._eval(target.value, frame)
            if not isinstance(container, (list, dict, np.ndarray)):
                raise ProgramRuntimeError(f"line {self.line}: {type(container).__name__} does not support item "
                                          f"assignment", line=self.line)
            key = self._eval(target.slice, frame)
            if isinstance(container, dict) and key not in container:
                self._want(len(container) + 1, "a dict")
            if isinstance(container, list) and isinstance(key, slice):
                self._want(len(container) + (self._len_of(value) or 0), "a list", count=False)
                self._want(self._len_of(value) or 0, "a list")
            container[key] = value
        else:
            raise ProgramRefusedError(f"line {self.line}: cannot assign to {_describe(target)}", line=self.line)

