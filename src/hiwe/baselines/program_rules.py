"""The rules of the restricted interpreter (:mod:`hiwe.baselines.interpreter`): its limits, what a program may use
(nodes, names, methods, ``math`` / ``np`` members), the static check that runs before anything of a program runs,
and the small values the evaluator passes around (frames, the program's own functions, control flow)."""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from hiwe.errors import (
    ConfigError,
    ProgramRefusedError,
    ProgramRuntimeError,
    ProgramSyntaxError,
)

if TYPE_CHECKING:
    from hiwe.baselines.interpreter import _Interpreter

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
