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
import math
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hiwe.errors import (
    ConfigError,
    HiWEError,
    PlanningError,
    ProgramError,
    ProgramLimitError,
    ProgramRefusedError,
    ProgramRuntimeError,
    ProgramSyntaxError,
)


@dataclass(frozen=True)
class InterpreterLimits:
    """The bounds of one program run (:func:`run_program`); ``--program.<field>`` on the command line."""

    max_steps: int = 200_000
    """AST nodes evaluated (statements and expressions, loop iterations included)"""
    max_time_s: float = 5.0
    """wall time of one program run, seconds (the primitives' own time included)"""
    max_size: int = 100_000
    """length of any one value: elements of a list / tuple / set / dict / array, characters of a string"""
    max_allocated: int = 2_000_000
    """total length of every list, string, dict, set and array a program creates (never freed): the memory budget"""
    max_int_bits: int = 4096
    """bit length of any integer an operation makes"""
    max_call_depth: int = 32
    """nested calls of the program's own functions"""
    max_source_chars: int = 20_000
    """length of the program text, characters"""
    max_nesting: int = 60
    """depth of the program's syntax tree"""

    def __post_init__(self) -> None:
        for name in ("max_steps", "max_size", "max_allocated", "max_int_bits", "max_call_depth", "max_source_chars",
                     "max_nesting"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"interpreter limit {name} must be an integer >= 1, got {v!r}")
        if not (isinstance(self.max_time_s, (int, float)) and math.isfinite(self.max_time_s) and self.max_time_s > 0):
            raise ConfigError(f"interpreter limit max_time_s must be > 0 seconds, got {self.max_time_s!r}")


@dataclass
class ProgramResult:
    """What a finished program left.

    Attributes:
        namespace: the program's top-level variables (its own names only).
        steps: evaluation steps used.
        wall_s: wall time of the run, seconds.
        printed: what the program printed, one string per ``print`` call.
    """

    namespace: dict[str, Any]
    steps: int
    wall_s: float
    printed: list[str] = field(default_factory=list)


# --- what a program may use --------------------------------------------------------------------------------------

_ALLOWED_NODES: tuple[type, ...] = (
    ast.Module, ast.Expr, ast.Assign, ast.AugAssign, ast.If, ast.For, ast.While, ast.Break, ast.Continue, ast.Pass,
    ast.FunctionDef, ast.Return, ast.arguments, ast.arg,
    ast.Constant, ast.Name, ast.Load, ast.Store, ast.BinOp, ast.UnaryOp, ast.BoolOp, ast.Compare, ast.IfExp,
    ast.Call, ast.keyword, ast.Attribute, ast.Subscript, ast.Slice, ast.List, ast.Tuple, ast.Dict, ast.Set,
    ast.ListComp, ast.SetComp, ast.DictComp, ast.GeneratorExp, ast.comprehension, ast.JoinedStr,
    ast.FormattedValue,
    ast.operator, ast.unaryop, ast.boolop, ast.cmpop, ast.expr_context,
)

#: ``math.<name>``: the functions and constants a program may use.
MATH_NAMES = ("pi", "tau", "e", "inf", "sqrt", "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "hypot",
              "radians", "degrees", "floor", "ceil", "fabs", "exp", "log", "isclose", "copysign")
#: ``np.<name>``: the numpy functions and constants a program may use (``np.linalg.norm`` too). Arrays are float.
NUMPY_NAMES = ("pi", "array", "asarray", "zeros", "ones", "full", "linspace", "arange", "mean", "sum", "min", "max",
               "abs", "sqrt", "sin", "cos", "tan", "arctan2", "arccos", "arcsin", "deg2rad", "rad2deg", "radians",
               "degrees", "clip", "cross", "dot", "round", "argmin", "argmax", "minimum", "maximum", "stack",
               "concatenate", "where", "exp", "floor", "ceil", "hypot", "isclose", "allclose", "unravel_index")

#: Methods a program may call, by the exact type of the object.
METHODS: dict[type, frozenset[str]] = {
    list: frozenset({"append", "extend", "pop", "insert", "index", "count", "remove", "reverse", "copy", "sort"}),
    tuple: frozenset({"index", "count"}),
    dict: frozenset({"get", "keys", "values", "items", "pop", "setdefault", "update", "copy"}),
    set: frozenset({"add", "discard", "remove", "copy", "union", "intersection", "difference"}),
    str: frozenset({"lower", "upper", "strip", "lstrip", "rstrip", "startswith", "endswith", "split", "join",
                    "title", "capitalize", "isdigit", "isalpha", "find"}),
    np.ndarray: frozenset({"tolist", "copy", "sum", "mean", "max", "min", "argmax", "argmin", "round", "flatten",
                           "reshape"}),
}
_ARRAY_ATTRIBUTES = frozenset({"shape", "size", "ndim"})
_SIZED = (list, tuple, dict, set, str, np.ndarray, range)
_FORMAT_WIDTH = re.compile(r"\d+")


class _Module:
    """A fixed set of a module's names (the only attributes a program can read of it)."""

    def __init__(self, name: str, members: dict[str, Any]) -> None:
        self.name = name
        self.members = members


class _Return(Exception):
    def __init__(self, value: Any) -> None:
        self.value = value


class _Break(Exception):
    pass


class _Continue(Exception):
    pass


class _Frame:
    """One scope: the program's top level, a function call, or a comprehension (which reads its parents)."""

    def __init__(self, parent: _Frame | None = None) -> None:
        self.vars: dict[str, Any] = {}
        self.parent = parent

    def lookup(self, name: str) -> tuple[bool, Any]:
        f: _Frame | None = self
        while f is not None:
            if name in f.vars:
                return True, f.vars[name]
            f = f.parent
        return False, None


class _Function:
    """A function the program defined (``def``): its parameters, defaults, body and the scope it was defined in."""

    def __init__(self, interp: _Interpreter, node: ast.FunctionDef, defaults: list[Any], closure: _Frame) -> None:
        self.interp, self.node, self.defaults, self.closure = interp, node, defaults, closure
        self.params = [a.arg for a in node.args.args]

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.interp.call_function(self, list(args), kwargs)


def check_program(source: str, limits: InterpreterLimits | None = None) -> ast.Module:
    """Parse ``source`` and refuse anything outside the allowed syntax and names, before any of it runs.

    Raises:
        ProgramSyntaxError: it does not parse, or is longer / more deeply nested than ``limits`` allow.
        ProgramRefusedError: a construct or name the interpreter does not allow (its line is in the message).
    """
    limits = limits or InterpreterLimits()
    if not isinstance(source, str):
        raise ProgramSyntaxError(f"the program must be text, got {type(source).__name__}")
    if len(source) > limits.max_source_chars:
        raise ProgramSyntaxError(f"the program is {len(source)} characters long; at most {limits.max_source_chars}")
    try:
        tree = ast.parse(source, mode="exec")
    except SyntaxError as e:
        raise ProgramSyntaxError(f"the program does not parse: {e.msg} (line {e.lineno})", line=e.lineno) from None
    except (RecursionError, MemoryError, ValueError) as e:
        raise ProgramSyntaxError(f"the program cannot be parsed safely: {type(e).__name__}") from None
    _check_tree(tree, limits.max_nesting)
    return tree


def _check_tree(tree: ast.AST, max_nesting: int) -> None:
    stack: list[tuple[ast.AST, int]] = [(tree, 0)]
    while stack:
        node, depth = stack.pop()
        line = getattr(node, "lineno", None)
        if depth > max_nesting:
            raise ProgramSyntaxError(f"the program is nested deeper than {max_nesting} levels", line=line)
        if not isinstance(node, _ALLOWED_NODES):
            raise ProgramRefusedError(f"line {line}: {_describe(node)} is not allowed in a program", line=line)
        bad = _bad_name(node)
        if bad is not None:
            raise ProgramRefusedError(f"line {line}: the name {bad!r} is not allowed (names beginning with '_' are "
                                      f"refused)", line=line)
        if isinstance(node, ast.FunctionDef):
            a = node.args
            if node.decorator_list or a.vararg or a.kwarg or a.kwonlyargs or a.posonlyargs or node.returns:
                raise ProgramRefusedError(f"line {line}: a function may take plain parameters only (no decorators, "
                                          f"*args, **kwargs, keyword-only parameters or annotations)", line=line)
        if isinstance(node, ast.arg) and node.annotation is not None:
            raise ProgramRefusedError(f"line {line}: annotations are not allowed", line=line)
        if isinstance(node, ast.Call) and any(k.arg is None for k in node.keywords):
            raise ProgramRefusedError(f"line {line}: **keyword arguments are not allowed", line=line)
        if isinstance(node, ast.comprehension) and node.is_async:
            raise ProgramRefusedError(f"line {line}: async comprehensions are not allowed", line=line)
        if isinstance(node, ast.Constant) and not isinstance(node.value, (int, float, str, bool, type(None))):
            raise ProgramRefusedError(f"line {line}: the constant {node.value!r} is not allowed", line=line)
        for child in ast.iter_child_nodes(node):
            stack.append((child, depth + 1))


def _bad_name(node: ast.AST) -> str | None:
    names: list[str] = []
    if isinstance(node, ast.Name):
        names.append(node.id)
    elif isinstance(node, ast.Attribute):
        names.append(node.attr)
    elif isinstance(node, ast.FunctionDef):
        names.append(node.name)
    elif isinstance(node, ast.arg):
        names.append(node.arg)
    elif isinstance(node, ast.keyword) and node.arg is not None:
        names.append(node.arg)
    return next((n for n in names if n.startswith("_")), None)


def _describe(node: ast.AST) -> str:
    what = {ast.Import: "import", ast.ImportFrom: "import", ast.ClassDef: "a class", ast.Lambda: "lambda",
            ast.With: "with", ast.Try: "try", ast.Raise: "raise", ast.Global: "global", ast.Nonlocal: "nonlocal",
            ast.Delete: "del", ast.Yield: "yield", ast.YieldFrom: "yield", ast.Await: "await",
            ast.AsyncFunctionDef: "an async function", ast.AsyncFor: "async for", ast.AsyncWith: "async with",
            ast.Starred: "a starred expression", ast.NamedExpr: "the := operator", ast.Assert: "assert",
            ast.AnnAssign: "an annotated assignment"}
    return what.get(type(node), f"the construct {type(node).__name__}")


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


class _Interpreter:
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

    # -- expressions --------------------------------------------------------------------------------------------

    def _eval(self, node: ast.expr, frame: _Frame) -> Any:
        self._tick(node)
        if isinstance(node, ast.Constant):
            if isinstance(node.value, str):
                self._want(len(node.value), "a string")
            return node.value
        if isinstance(node, ast.Name):
            return self._name(node.id, frame)
        if isinstance(node, ast.BinOp):
            return self._binop(node.op, self._eval(node.left, frame), self._eval(node.right, frame))
        if isinstance(node, ast.UnaryOp):
            v = self._eval(node.operand, frame)
            if isinstance(node.op, ast.Not):
                return not self._truth(v)
            _numeric(v, self.line)
            return self._made({ast.USub: lambda x: -x, ast.UAdd: lambda x: +x,
                               ast.Invert: lambda x: ~x}[type(node.op)](v))
        if isinstance(node, ast.BoolOp):
            is_and = isinstance(node.op, ast.And)
            v: Any = None
            for value in node.values:
                v = self._eval(value, frame)
                if self._truth(v) != is_and:
                    return v
            return v
        if isinstance(node, ast.Compare):
            left = self._eval(node.left, frame)
            if len(node.ops) == 1:  # one comparison keeps its value (an array compared elementwise is a mask)
                return self._made(_COMPARE[type(node.ops[0])](left, self._eval(node.comparators[0], frame)))
            for op, comp in zip(node.ops, node.comparators):
                right = self._eval(comp, frame)
                if not self._truth(_COMPARE[type(op)](left, right)):
                    return False
                left = right
            return True
        if isinstance(node, ast.IfExp):
            return self._eval(node.body if self._truth(self._eval(node.test, frame)) else node.orelse, frame)
        if isinstance(node, ast.Call):
            return self._call(node, frame)
        if isinstance(node, ast.Attribute):
            return self._attribute(self._eval(node.value, frame), node.attr, call=False)
        if isinstance(node, ast.Subscript):
            container = self._eval(node.value, frame)
            key = self._eval(node.slice, frame)
            if not isinstance(container, (list, tuple, dict, str, np.ndarray)):
                raise ProgramRuntimeError(f"line {self.line}: {type(container).__name__} is not subscriptable",
                                          line=self.line)
            item = container[key]
            if isinstance(key, slice) and isinstance(container, (list, tuple, str)):
                return self._made(item)  # a copy
            if isinstance(item, np.ndarray) and item.base is None:
                return self._made(item)  # fancy indexing copies; a plain slice is a view
            return item
        if isinstance(node, ast.Slice):
            parts = [None if p is None else self._eval(p, frame) for p in (node.lower, node.upper, node.step)]
            return slice(*parts)
        if isinstance(node, ast.List):
            self._want(len(node.elts), "a list")
            return [self._eval(e, frame) for e in node.elts]
        if isinstance(node, ast.Tuple):
            self._want(len(node.elts), "a tuple")
            return tuple(self._eval(e, frame) for e in node.elts)
        if isinstance(node, ast.Set):
            self._want(len(node.elts), "a set")
            return {self._eval(e, frame) for e in node.elts}
        if isinstance(node, ast.Dict):
            self._want(len(node.keys), "a dict")
            return {self._eval(k, frame): self._eval(v, frame) for k, v in zip(node.keys, node.values)
                    if k is not None}
        if isinstance(node, (ast.ListComp, ast.GeneratorExp, ast.SetComp)):
            items: list[Any] = []
            self._comprehension(node.generators, 0, frame, lambda f: items.append(self._eval(node.elt, f)), items)
            return set(items) if isinstance(node, ast.SetComp) else items
        if isinstance(node, ast.DictComp):
            out: dict[Any, Any] = {}
            pairs: list[Any] = []

            def put(f: _Frame) -> None:
                out[self._eval(node.key, f)] = self._eval(node.value, f)
                pairs.append(None)

            self._comprehension(node.generators, 0, frame, put, pairs)
            return out
        if isinstance(node, ast.JoinedStr):
            parts = [self._eval(v, frame) for v in node.values]
            s = "".join(p if isinstance(p, str) else str(p) for p in parts)
            self._want(len(s), "a string")
            return s
        if isinstance(node, ast.FormattedValue):
            value = self._eval(node.value, frame)
            spec = "" if node.format_spec is None else self._eval(node.format_spec, frame)
            if any(int(w) > 200 for w in _FORMAT_WIDTH.findall(spec)):
                raise ProgramLimitError(f"line {self.line}: format width {spec!r} is too large", line=self.line)
            if node.conversion == ord("r"):
                value = repr(value)
            elif node.conversion == ord("s"):
                value = str(value)
            elif node.conversion == ord("a"):
                value = ascii(value)
            s = format(value, spec)
            self._want(len(s), "a string")
            return s
        raise ProgramRefusedError(f"line {self.line}: {_describe(node)} is not allowed", line=self.line)

    def _comprehension(self, gens: list[ast.comprehension], i: int, frame: _Frame, emit: Callable[[_Frame], None],
                       out: list[Any]) -> None:
        inner = _Frame(frame) if i == 0 else frame
        g = gens[i]
        for item in list(self._iterable(self._eval(g.iter, inner if i else frame))):
            self._tick(g.target)
            self._assign(g.target, item, inner)
            if all(self._truth(self._eval(c, inner)) for c in g.ifs):
                if i + 1 < len(gens):
                    self._comprehension(gens, i + 1, inner, emit, out)
                else:
                    emit(inner)
                    self._want(1, "a comprehension")
                    if len(out) > self.limits.max_size:
                        raise ProgramLimitError(f"line {self.line}: a comprehension of more than "
                                                f"{self.limits.max_size} elements", line=self.line)

    def _name(self, name: str, frame: _Frame) -> Any:
        found, value = frame.lookup(name)
        if found:
            return value
        if name in self.primitives:
            return self.primitives[name]
        if name in self.builtins:
            return self.builtins[name]
        raise ProgramRuntimeError(f"line {self.line}: name {name!r} is not defined (primitives: "
                                  f"{', '.join(sorted(self.primitives)) or 'none'})", line=self.line)

    def _binop(self, op: ast.operator, a: Any, b: Any) -> Any:
        if isinstance(op, ast.Mod) and isinstance(a, str):
            raise ProgramRefusedError(f"line {self.line}: %-formatting is not allowed; use an f-string",
                                      line=self.line)
        if isinstance(op, ast.Mult):
            for seq, n in ((a, b), (b, a)):
                if isinstance(seq, (list, tuple, str)) and isinstance(n, int):
                    self._want(len(seq) * max(n, 0), f"a {type(seq).__name__}", count=False)
        if isinstance(op, ast.Add) and isinstance(a, (list, tuple, str)) and type(a) is type(b):
            self._want(len(a) + len(b), f"a {type(a).__name__}", count=False)
        if isinstance(a, int) and isinstance(b, int) and not isinstance(a, bool) and not isinstance(b, bool):
            bits = max(a.bit_length(), 1), max(b.bit_length(), 1)
            if isinstance(op, ast.Pow) and b > 0 and abs(a) > 1 and (bits[0] - 1) * b > self.limits.max_int_bits:
                raise ProgramLimitError(f"line {self.line}: {a} ** {b} is over {self.limits.max_int_bits} bits",
                                        line=self.line)
            if isinstance(op, ast.LShift) and b > self.limits.max_int_bits:
                raise ProgramLimitError(f"line {self.line}: << {b} is over {self.limits.max_int_bits} bits",
                                        line=self.line)
            if isinstance(op, ast.Mult) and bits[0] + bits[1] > self.limits.max_int_bits + 1:
                raise ProgramLimitError(f"line {self.line}: a product of more than {self.limits.max_int_bits} bits",
                                        line=self.line)
        if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
            try:
                shape = np.broadcast_shapes(np.shape(a), np.shape(b))
            except ValueError as e:
                raise ProgramRuntimeError(f"line {self.line}: {e}", line=self.line) from None
            if isinstance(op, ast.MatMult):
                shape = _matmul_shape(np.shape(a), np.shape(b), self.line)
            self._want(int(np.prod(shape)), "an array", count=False)
        if isinstance(op, ast.Pow) and isinstance(a, (int, float)) and isinstance(b, (int, float)):
            try:
                return self._made(a ** b)
            except OverflowError as e:
                raise ProgramRuntimeError(f"line {self.line}: {e}", line=self.line) from None
        return self._made(_BINOPS[type(op)](a, b))

    def _attribute(self, obj: Any, attr: str, *, call: bool) -> Any:
        if isinstance(obj, _Module):
            if attr not in obj.members:
                raise ProgramRefusedError(f"line {self.line}: {obj.name}.{attr} is not available (allowed: "
                                          f"{', '.join(sorted(obj.members))})", line=self.line)
            return obj.members[attr]
        if isinstance(obj, np.ndarray) and attr in _ARRAY_ATTRIBUTES:
            return getattr(obj, attr)
        allowed = METHODS.get(type(obj), frozenset())
        if call and attr in allowed:
            return self._method(obj, attr)
        what = "method" if call else "attribute"
        raise ProgramRefusedError(f"line {self.line}: the {what} {type(obj).__name__}.{attr} is not allowed",
                                  line=self.line)

    def _method(self, obj: Any, attr: str) -> Callable[..., Any]:
        bound = getattr(obj, attr)

        def method(*args: Any, **kwargs: Any) -> Any:
            if attr in ("extend", "update"):  # grows obj in place: the growth counts
                added = sum(self._len_of(a) or 0 for a in args)
                self._want(len(obj) + added, f"a {type(obj).__name__}", count=False)
                self._want(added, f"a {type(obj).__name__}")
            elif attr in ("append", "insert", "add", "setdefault"):
                self._want(len(obj) + 1, f"a {type(obj).__name__}", count=False)
                self._want(1)
            elif attr == "union":
                self._want(len(obj) + sum(self._len_of(a) or 0 for a in args), "a set", count=False)
            elif attr == "join":
                items = list(self._iterable(args[0])) if args else []
                self._want(sum(len(x) if isinstance(x, str) else 0 for x in items) + len(obj) * len(items),
                           "a string", count=False)
                args = (items,)
            result = bound(*args, **kwargs)
            if attr in ("keys", "values", "items"):
                result = list(result)
            return self._made(result)

        method._hiwe_safe = True  # type: ignore[attr-defined]
        method.__name__ = attr
        return method

    def _call(self, node: ast.Call, frame: _Frame) -> Any:
        if isinstance(node.func, ast.Attribute):
            fn = self._attribute(self._eval(node.func.value, frame), node.func.attr, call=True)
        else:
            fn = self._eval(node.func, frame)
        args = [self._eval(a, frame) for a in node.args]
        kwargs = {k.arg: self._eval(k.value, frame) for k in node.keywords if k.arg is not None}
        allowed = (isinstance(fn, _Function) or any(fn is p for p in self.primitives.values())
                   or getattr(fn, "_hiwe_safe", False))
        if not allowed:
            raise ProgramRefusedError(f"line {self.line}: calling {_callable_name(fn)} is not allowed (only the "
                                      f"primitives, the safe builtins and the program's own functions)",
                                      line=self.line)
        line = self.line
        try:
            result = fn(*args, **kwargs)
        except ProgramError as e:  # a primitive's own (an unknown object...): said with the program's line
            if e.line is None and line is not None:
                raise type(e)(f"line {line}: {e}", line=line) from None
            raise
        except PlanningError as e:
            if e.line is None:
                e.line = line
            raise
        self.line = line
        return self._made(result) if not isinstance(fn, _Function) else result

    def call_function(self, fn: _Function, args: list[Any], kwargs: dict[str, Any]) -> Any:
        params = fn.params
        if len(args) > len(params):
            raise ProgramRuntimeError(f"line {self.line}: {fn.node.name}() takes {len(params)} arguments, "
                                      f"{len(args)} given", line=self.line)
        frame = _Frame(fn.closure)
        n_required = len(params) - len(fn.defaults)
        for i, p in enumerate(params):
            if i < len(args):
                if p in kwargs:
                    raise ProgramRuntimeError(f"line {self.line}: {fn.node.name}() got {p!r} twice", line=self.line)
                frame.vars[p] = args[i]
            elif p in kwargs:
                frame.vars[p] = kwargs[p]
            elif i >= n_required:
                frame.vars[p] = fn.defaults[i - n_required]
            else:
                raise ProgramRuntimeError(f"line {self.line}: {fn.node.name}() is missing the argument {p!r}",
                                          line=self.line)
        unknown = set(kwargs) - set(params)
        if unknown:
            raise ProgramRuntimeError(f"line {self.line}: {fn.node.name}() has no parameter "
                                      f"{sorted(unknown)[0]!r}", line=self.line)
        self.depth += 1
        try:
            if self.depth > self.limits.max_call_depth:
                raise ProgramLimitError(f"line {self.line}: calls nested deeper than {self.limits.max_call_depth} "
                                        f"(endless recursion?)", line=self.line)
            self._block(fn.node.body, frame)
        except _Return as r:
            return r.value
        except (_Break, _Continue):
            raise ProgramRefusedError(f"line {self.line}: break / continue outside a loop", line=self.line) from None
        finally:
            self.depth -= 1
        return None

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


def _as_load(target: ast.expr) -> ast.expr:
    """The expression that reads what ``target`` (an augmented assignment's target) names."""
    node = ast.fix_missing_locations(ast.copy_location(_load_copy(target), target))
    return node


def _load_copy(t: ast.expr) -> ast.expr:
    if isinstance(t, ast.Name):
        return ast.Name(id=t.id, ctx=ast.Load(), lineno=t.lineno, col_offset=t.col_offset)
    if isinstance(t, ast.Subscript):
        return ast.Subscript(value=t.value, slice=t.slice, ctx=ast.Load(), lineno=t.lineno, col_offset=t.col_offset)
    raise ProgramRefusedError(f"line {t.lineno}: cannot update {_describe(t)}", line=t.lineno)


def _matmul_shape(a: tuple[int, ...], b: tuple[int, ...], line: int | None) -> tuple[int, ...]:
    """The shape of ``a @ b`` for vectors and matrices (higher ranks are refused: their broadcasting can blow up)."""
    if len(a) > 2 or len(b) > 2 or not a or not b:
        raise ProgramRuntimeError(f"line {line}: @ takes vectors and matrices only", line=line)
    if a[-1] != b[0]:
        raise ProgramRuntimeError(f"line {line}: @ of shapes {a} and {b}", line=line)
    return tuple(a[:-1]) + tuple(b[1:])


def _numeric(v: Any, line: int | None) -> None:
    if not isinstance(v, (int, float, np.ndarray, np.floating, np.integer)):
        raise ProgramRuntimeError(f"line {line}: a number was expected, got {type(v).__name__}", line=line)


def _callable_name(fn: Any) -> str:
    if isinstance(fn, _Module):
        return f"the module {fn.name}"
    return type(fn).__name__ if not callable(fn) else f"{type(fn).__name__} {getattr(fn, '__name__', '')}".strip()


_BINOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b, ast.FloorDiv: lambda a, b: a // b, ast.Mod: lambda a, b: a % b,
    ast.Pow: lambda a, b: a ** b, ast.LShift: lambda a, b: a << b, ast.RShift: lambda a, b: a >> b,
    ast.BitOr: lambda a, b: a | b, ast.BitAnd: lambda a, b: a & b, ast.BitXor: lambda a, b: a ^ b,
    ast.MatMult: lambda a, b: a @ b,
}
_COMPARE: dict[type, Callable[[Any, Any], Any]] = {
    ast.Eq: lambda a, b: a == b, ast.NotEq: lambda a, b: a != b, ast.Lt: lambda a, b: a < b,
    ast.LtE: lambda a, b: a <= b, ast.Gt: lambda a, b: a > b, ast.GtE: lambda a, b: a >= b,
    ast.Is: lambda a, b: a is b, ast.IsNot: lambda a, b: a is not b, ast.In: lambda a, b: a in b,
    ast.NotIn: lambda a, b: a not in b,
}

__all__ = ["METHODS", "MATH_NAMES", "NUMPY_NAMES", "InterpreterLimits", "ProgramResult", "check_program",
           "run_program"]
