"""Every command line in README.md's shell blocks is parsed by the real ``hiwe`` parser; the offline ones run.

A README whose examples no longer parse (a renamed flag, a removed command) fails here, not in a user's shell.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from hiwe.cli import COMMANDS, main, parse_command

README = Path(__file__).resolve().parents[1] / "README.md"


def readme_commands() -> list[list[str]]:
    """The ``hiwe`` command lines of README.md's ```bash blocks (continuations joined, comments and the
    ``.venv/bin/`` prefix and environment assignments dropped), as argument lists after ``hiwe``."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            while words and re.fullmatch(r"[A-Z_]+=.*", words[0]):  # FOO=... hiwe ...
                words.pop(0)
            if words and words[0].endswith("hiwe"):
                out.append(words[1:])
    return out


COMMAND_LINES = readme_commands()

#: Commands that run offline and quickly here: the default pointer and planner, HiWE's own tasks, no training,
#: no large matrix, and nothing written into the checkout.
_NEEDS_MORE = ("qwen", "openai", "hf", "ray", "robosuite", "--render", "--preset", "all", "report")


def _runs_offline(args: list[str]) -> bool:
    return args[0] in ("run", "tasks", "presets", "plan") and not any(w in _NEEDS_MORE for w in args)


def test_the_readme_has_command_lines_for_every_documented_command():
    assert len(COMMAND_LINES) >= 15
    assert {a[0] for a in COMMAND_LINES} >= {"run", "plan", "eval", "report", "presets", "point-eval", "tasks"}


@pytest.mark.parametrize("args", COMMAND_LINES, ids=[" ".join(a)[:60] for a in COMMAND_LINES])
def test_readme_command_parses_with_the_real_parser(args):
    if args[-1] in ("--help", "-h"):
        with pytest.raises(SystemExit) as e:
            parse_command(args)
        assert e.value.code == 0
        return
    name, cfg = parse_command(args)
    assert name in COMMANDS and type(cfg).__name__.endswith("Config")


@pytest.mark.parametrize("args", [a for a in COMMAND_LINES if _runs_offline(a) and a[-1] != "--help"],
                         ids=lambda a: " ".join(a)[:60])
def test_offline_readme_command_runs(args, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # outputs/ lands in the temporary directory
    rc = main(args)
    out = capsys.readouterr().out
    assert rc in (0, 1), out  # 1 = an episode that ran and failed its task check; 2 would be bad input
    if args[0] == "run":
        assert "outcome: " in out and list(tmp_path.glob("outputs/*/result.json"))


def test_readme_python_examples_run(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks
    for i, code in enumerate(blocks):
        script = tmp_path / f"example{i}.py"
        script.write_text(code)
        proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True,
                              timeout=300, env=os.environ | {"MUJOCO_GL": "egl"})
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert proc.stdout.strip()  # the example prints what it shows
