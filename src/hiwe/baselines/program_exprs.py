"""The expressions of the restricted interpreter (:mod:`hiwe.baselines.interpreter`): evaluation, names,
operators, attribute and method access, calls of primitives and of the program's own functions. A mixin of its
evaluator; every check it makes is one of :mod:`hiwe.baselines.program_rules`."""

from __future__ import annotations

import ast
from collections.abc import Callable
from typing import Any

import numpy as np

from hiwe.baselines.program_rules import (
    _ARRAY_ATTRIBUTES,
    _BINOPS,
    _COMPARE,
    _FORMAT_WIDTH,
    METHODS,
    _Break,
    _callable_name,
    _Continue,
    _describe,
    _Frame,
    _Function,
    _matmul_shape,
    _Module,
    _numeric,
    _Return,
)
from hiwe.errors import (
    PlanningError,
    ProgramError,
    ProgramLimitError,
    ProgramRefusedError,
    ProgramRuntimeError,
)


class _Expressions:
    """Expression evaluation of :class:`hiwe.baselines.interpreter._Interpreter` (its state: ``limits``, ``line``,
    ``steps``, ``allocated``, ``depth``, ``primitives``, ``builtins``; its bookkeeping: ``_tick``, ``_want``, ``_made``,
    ``_iterable``, ``_truth``, ``_block``)."""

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

