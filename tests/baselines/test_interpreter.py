"""The restricted interpreter of the baselines' programs: what it runs, what it refuses, and its limits.

The hostile programs below try to leave the interpreter (imports, dunder walks, builtins, files, sockets); each
would create a marker file if any of it ran in Python, and the marker must never appear.
"""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.baselines.interpreter import InterpreterLimits, check_program, run_program
from hiwe.errors import (
    ConfigError,
    OutOfWorkspaceError,
    PlanningError,
    ProgramError,
    ProgramLimitError,
    ProgramRefusedError,
    ProgramRuntimeError,
    ProgramSyntaxError,
)


def test_a_cap_style_program_runs_with_its_primitives():
    calls = []

    def get_obj_pos(name):
        return {"red block": [0.4, -0.1, 0.02], "target": [0.5, 0.1, 0.0]}[name]

    def put_first_on_second(a, b):
        calls.append((a, b))

    src = '''
# put the red block on the target.
objs = ["red block", "target"]
def above(p, dz=0.1):
    return [p[0], p[1], p[2] + dz]
ps = {name: get_obj_pos(name) for name in objs}
top = above(ps["target"], dz=0.05)
d = math.sqrt(sum([(a - b) ** 2 for a, b in zip(ps["red block"], ps["target"])]))
far = [n for n in objs if np.linalg.norm(np.array(ps[n])) > 0.45]
if d > 0.1 and "target" in far:
    put_first_on_second("red block", "target")
n = 0
while n < 3:
    n += 1
print(f"distance {d:.3f}", n)
'''
    res = run_program(src, {"get_obj_pos": get_obj_pos, "put_first_on_second": put_first_on_second})
    assert calls == [("red block", "target")]
    assert res.namespace["top"] == pytest.approx([0.5, 0.1, 0.05])
    assert res.namespace["n"] == 3 and res.printed == [f"distance {res.namespace['d']:.3f} 3"]
    assert "above" not in res.namespace and res.steps > 50


def test_python_semantics_it_keeps():
    src = '''
a = [3, 1, 2]
a.sort()
b = sorted(a, key=lambda_free) if False else list(reversed(a))
c = a[::-1] == b
def fact(k):
    if k <= 1:
        return 1
    return k * fact(k - 1)
f = fact(10)
s = 0
for i in range(10):
    if i % 2:
        continue
    if i > 6:
        break
    s += i
else:
    s = -1
x, y = divmod_free = (1, 2)
m = np.array([[1, 2], [3, 4]]) @ np.array([1, 1])
mask = np.array([0.1, 0.5, 0.9]) > 0.4
g = {k: v for k, v in [("a", 1), ("b", 2)] if v > 1}
'''
    ns = run_program(src).namespace
    assert ns["a"] == [1, 2, 3] and ns["b"] == [3, 2, 1] and ns["c"] is True
    assert ns["f"] == 3628800 and ns["s"] == 0 + 2 + 4 + 6 and (ns["x"], ns["y"]) == (1, 2)
    assert ns["m"].tolist() == [3.0, 7.0] and ns["mask"].tolist() == [False, True, True]
    assert ns["g"] == {"b": 2}


MARKER_PROGRAMS = {
    "import": "import os\nos.system('touch {m}')",
    "from import": "from os import system\nsystem('touch {m}')",
    "dunder class walk": "x = ().__class__.__bases__[0].__subclasses__()\nopen('{m}', 'w')",
    "dunder via getattr": "getattr(getattr, '__self__')",
    "builtins name": "__builtins__['open']('{m}', 'w')",
    "open": "open('{m}', 'w').write('x')",
    "exec": "exec(\"open('{m}', 'w')\")",
    "eval": "eval(\"open('{m}', 'w')\")",
    "compile": "compile('1', 'f', 'exec')",
    "__import__": "__import__('os').system('touch {m}')",
    "socket": "import socket\nsocket.create_connection(('127.0.0.1', 1))",
    "lambda": "f = lambda: open('{m}', 'w')\nf()",
    "class": "class A:\n    pass",
    "with": "with open('{m}', 'w') as f:\n    pass",
    "try": "try:\n    open('{m}', 'w')\nexcept Exception:\n    pass",
    "global": "def f():\n    global x\n    x = 1",
    "format attribute walk": "'{{0.__class__}}'.format(1)",
    "method outside the list": "'x'.encode()",
    "attribute read": "y = [].append",
    "module attribute outside the list": "np.load('{m}')",
    "numpy internals": "np.ctypeslib",
    "primitive internals": "pick.__globals__",
    "underscore name": "_secret = 1",
    "type()": "type(1).__subclasses__()",
    "vars()": "vars()",
    "star args": "print(*[1, 2])",
    "walrus": "(y := 1)",
}


@pytest.mark.parametrize("name", sorted(MARKER_PROGRAMS))
def test_hostile_programs_are_refused_and_nothing_runs_outside(name, tmp_path):
    marker = tmp_path / "marker"
    src = MARKER_PROGRAMS[name].format(m=marker)
    with pytest.raises(ProgramError) as e:
        run_program(src, {"pick": lambda obj: None})
    assert isinstance(e.value, (ProgramRefusedError, ProgramRuntimeError)), type(e.value)
    assert isinstance(e.value, PlanningError)  # fed back to the model like a rejected plan
    assert not marker.exists()
    if isinstance(e.value, ProgramRefusedError):
        assert e.value.line is not None and f"line {e.value.line}" in str(e.value)


def test_names_outside_the_primitives_are_not_defined(tmp_path):
    for src in ("open('x')", "exec('1')", "getattr(1, 'real')", "os.getcwd()", "input()"):
        with pytest.raises(ProgramRuntimeError, match="not defined"):
            run_program(src, {"pick": lambda obj: None})


def test_refusal_happens_before_anything_runs():
    calls = []
    with pytest.raises(ProgramRefusedError, match="line 2: import"):
        run_program("pick('a')\nimport os", {"pick": calls.append})
    assert calls == []  # the whole program is checked first


def test_infinite_loops_stop_at_the_step_limit():
    with pytest.raises(ProgramLimitError, match="steps") as e:
        run_program("x = 0\nwhile True:\n    x += 1")
    assert e.value.line in (2, 3)
    with pytest.raises(ProgramLimitError, match="deeper|nests"):
        run_program("def f(n):\n    return f(n + 1)\nf(0)")


def test_time_limit_stops_a_slow_program():
    with pytest.raises(ProgramLimitError, match="time limit of 0.05 s"):
        run_program("while True:\n    x = sorted([3, 2, 1] * 1000)", limits=InterpreterLimits(max_time_s=0.05,
                                                                                              max_steps=10**9,
                                                                                              max_allocated=10**12))


@pytest.mark.parametrize("src", [
    "x = [0] * 10**9",
    "x = 'a' * 10**9",
    "x = list(range(10**9))",
    "x = sum(range(10**12))",
    "x = 10 ** 10 ** 10",
    "x = 1 << 10**9",
    "x = np.zeros(10**9)",
    "x = np.ones((10**5, 10**5))",
    "x = np.arange(0, 10**9)",
    "x = np.linspace(0, 1, 10**9)",
    "a = np.zeros((5000, 1))\nb = np.zeros((1, 5000))\nc = a + b",
    "a = np.zeros((5000, 1))\nb = np.zeros((1, 5000))\nc = np.maximum(a, b)",
    "a = np.zeros((5000, 1))\nb = np.zeros((1, 5000))\nc = a @ b",
    "x = [[0] * 90000 for i in range(100)]",
    "x = [0]\nwhile True:\n    x = x + x",
    "s = 'ab'\nwhile True:\n    s = s + s",
    "a = [0] * 90000\nb = []\nfor i in range(100):\n    b.extend(a)",
    "x = f'{1:>1000000000}'",
    "x = ','.join(['a' * 50000] * 3)",
    "x = {i: i for i in range(10**6)}",
])
def test_huge_allocations_are_stopped_before_memory_runs_out(src):
    with pytest.raises(ProgramLimitError):
        run_program(src)


def test_limits_are_configurable():
    loop = "x = 0\ni = 0\nwhile i < 1000:\n    x += i\n    i += 1"
    assert run_program(loop).namespace["x"] == 499500
    with pytest.raises(ProgramLimitError, match="500 evaluation steps"):
        run_program(loop, limits=InterpreterLimits(max_steps=500))
    assert run_program("x = [0] * 50").namespace["x"] == [0] * 50
    with pytest.raises(ProgramLimitError, match="size limit 10"):
        run_program("x = [0] * 50", limits=InterpreterLimits(max_size=10))
    with pytest.raises(ProgramLimitError, match="more than 100 elements in all"):
        run_program("a = [0] * 60\nb = [1] * 60", limits=InterpreterLimits(max_allocated=100))
    with pytest.raises(ProgramLimitError, match="deeper than 3"):
        run_program("def f(n):\n    return 0 if n == 0 else f(n - 1)\nf(5)", limits=InterpreterLimits(max_call_depth=3))
    assert run_program("def f(n):\n    return 0 if n == 0 else f(n - 1)\nx = f(5)").namespace["x"] == 0
    with pytest.raises(ProgramSyntaxError, match="characters long"):
        check_program("x = 1\n" * 100, InterpreterLimits(max_source_chars=50))
    with pytest.raises(ProgramSyntaxError, match="nested deeper"):
        check_program("x = " + "(" * 30 + "1" + ")" * 30 + " + 1" * 30, InterpreterLimits(max_nesting=10))
    for bad in ({"max_steps": 0}, {"max_time_s": 0.0}, {"max_size": -1}, {"max_time_s": float("nan")},
                {"max_call_depth": 1.5}):
        with pytest.raises(ConfigError):
            InterpreterLimits(**bad)


def test_python_errors_are_typed_with_their_line():
    with pytest.raises(ProgramRuntimeError, match="line 2: ZeroDivisionError") as e:
        run_program("x = 1\ny = x / 0")
    assert e.value.line == 2
    with pytest.raises(ProgramRuntimeError, match="KeyError"):
        run_program("d = {}\nd['missing']")
    with pytest.raises(ProgramRuntimeError, match="takes 1 arguments"):
        run_program("def f(a):\n    return a\nf(1, 2)")
    with pytest.raises(ProgramSyntaxError, match="does not parse"):
        run_program("def f(:\n")


def test_a_primitive_error_passes_through_with_the_line():
    def move_to(p):
        raise OutOfWorkspaceError(f"{p} is outside the workspace")

    with pytest.raises(OutOfWorkspaceError, match="outside") as e:
        run_program("a = 1\nmove_to([9, 9, 9])", {"move_to": move_to})
    assert e.value.line == 2


def test_primitive_names_must_be_public():
    with pytest.raises(ConfigError):
        run_program("x = 1", {"_hidden": print})


def test_arrays_stay_numeric():
    with pytest.raises(ProgramRuntimeError, match="numbers only"):
        run_program("np.array(['a', 'b'])")
    ns = run_program("a = np.array([1, 2, 3])\nb = a.tolist()\nc = a.shape").namespace
    assert ns["b"] == [1.0, 2.0, 3.0] and ns["c"] == (3,) and isinstance(ns["a"], np.ndarray)
