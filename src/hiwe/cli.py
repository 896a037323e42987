"""The ``hiwe`` command: ``hiwe <command> [options]``.

=================  ===================================================  ================================================
command            what it does                                         its options (one flag per field)
=================  ===================================================  ================================================
``run``            one episode: outcome, timings, result.json, images   :class:`hiwe.commands.run.RunConfig`
``plan``           the planner's prompt, answers and plan of one scene  :class:`hiwe.commands.plan.PlanCommandConfig`
``eval``           the evaluation matrix (resumable, parallel, tables)  :class:`hiwe.eval.config.EvalConfig`
``report``         tables and plots of a stored evaluation              :class:`hiwe.eval.cli.ReportConfig`
``view``           an episode's Rerun recording (viewer or summary)     :class:`hiwe.commands.view.ViewConfig`
``presets``        the paper's tables as named presets                  :class:`hiwe.eval.cli.PresetsConfig`
``point-eval``     the point-accuracy benchmark of a pointer            :class:`hiwe.perception.cli.PointEvalConfig`
``tasks``          the tasks and their instructions                     :class:`hiwe.commands.tasks.TasksConfig`
``data pointing``  the lite pointer's generated dataset                 :class:`hiwe.commands.lite.PointingDataConfig`
``train pointer``  the lite pointer's training run                      :class:`hiwe.perception.lite.TrainPointerConfig`
``data build-      a PointVLM training mixture from a recipe             :class:`hiwe.commands.pointvlm.
mixture``                                                               BuildMixtureConfig`
``train pointvlm`` fine-tuning a Qwen-VL checkpoint on a mixture          :class:`hiwe.pointvlm.sft.TrainPointVLMConfig`
``train data-      Table 3: build, train, evaluate each recipe           :class:`hiwe.pointvlm.table3.
composition``                                                           DataCompositionConfig`
``collect``        successful episodes recorded as demonstrations        :class:`hiwe.demos.collect.CollectConfig`
``train bc``       the keyframe behaviour-cloning policy                :class:`hiwe.bc.train.TrainBCConfig`
``train data-      the data-scaling study: collect, train, evaluate, fit  :class:`hiwe.bc.study.DataScalingConfig`
scaling``
=================  ===================================================  ================================================

The options come from the configuration dataclasses through :func:`hiwe.config.parse` (tyro): the same names
everywhere (``--pointer.backend``, ``--planner.openai.model``, ``--output_dir``), ``--config FILE`` for a YAML
file of the same tree, ``hiwe <command> --help`` for every option with its default. Bad input is a one-line
error naming the flag, with exit code 2. Two-word commands (``hiwe train pointer``) name a family and a member.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Sequence
from typing import Any, NamedTuple

os.environ.setdefault("MUJOCO_GL", "egl")

from hiwe.config import parse  # noqa: E402
from hiwe.errors import ConfigError, HiWEError  # noqa: E402


class Command(NamedTuple):
    """A subcommand: its help line, and its config class and function as ``module:attribute`` (imported when
    the command runs, so ``hiwe tasks`` never imports torch)."""

    help: str
    config: str
    run: str


COMMANDS: dict[str, Command] = {
    "run": Command("run one episode (outcome, timings, result.json, points picture, video)",
                   "hiwe.commands.run:RunConfig", "hiwe.commands.run:cmd_run"),
    "plan": Command("show the planner's prompt, answer and plan for one task and seed",
                    "hiwe.commands.plan:PlanCommandConfig", "hiwe.commands.plan:cmd_plan"),
    "eval": Command("evaluate over tasks x seed groups x episodes (resumable, parallel)",
                    "hiwe.eval.config:EvalConfig", "hiwe.eval.cli:cmd_eval"),
    "report": Command("tables (Markdown, CSV) and plots (PNG) of stored results",
                      "hiwe.eval.cli:ReportConfig", "hiwe.eval.cli:cmd_report"),
    "view": Command("open an episode's Rerun recording (hiwe run/eval --viz rerun); --summary prints it",
                    "hiwe.commands.view:ViewConfig", "hiwe.commands.view:cmd_view"),
    "presets": Command("list the evaluation presets (the paper's tables) and their variants",
                       "hiwe.eval.cli:PresetsConfig", "hiwe.eval.cli:cmd_presets"),
    "point-eval": Command("point-accuracy benchmark of a pointer (oracle = ceiling)",
                          "hiwe.perception.cli:PointEvalConfig", "hiwe.perception.cli:cmd_point_eval"),
    "tasks": Command("list tasks and their instructions (--render DIR draws them)",
                     "hiwe.commands.tasks:TasksConfig", "hiwe.commands.tasks:cmd_tasks"),
    "data pointing": Command("generate the pointing dataset of the task scenes (train and held-out splits)",
                             "hiwe.commands.lite:PointingDataConfig", "hiwe.commands.lite:cmd_data_pointing"),
    "train pointer": Command("train the lite pointer on a pointing dataset (CPU, resumable, report)",
                             "hiwe.perception.lite.train:TrainPointerConfig", "hiwe.commands.lite:cmd_train_pointer"),
    "data build-mixture": Command("build a PointVLM training mixture (sharded JSONL + manifest) from a recipe",
                                  "hiwe.commands.pointvlm:BuildMixtureConfig",
                                  "hiwe.commands.pointvlm:cmd_build_mixture"),
    "train pointvlm": Command("fine-tune a Qwen-VL checkpoint on a mixture (LoRA or full, resumable)",
                              "hiwe.pointvlm.sft:TrainPointVLMConfig", "hiwe.commands.pointvlm:cmd_train_pointvlm"),
    "train data-composition": Command("Table 3: build, train, evaluate each data recipe (GPU; --dry_run prints)",
                                      "hiwe.pointvlm.table3:DataCompositionConfig",
                                      "hiwe.pointvlm.table3:cmd_data_composition"),
    "collect": Command("record successful episodes as demonstrations (LeRobot v3, RLBench, robomimic; resumable)",
                       "hiwe.demos.collect:CollectConfig", "hiwe.demos.collect:cmd_collect"),
    "train bc": Command("train the keyframe behaviour-cloning policy on demonstrations (CPU, resumable, report)",
                        "hiwe.bc.train:TrainBCConfig", "hiwe.bc.train:cmd_train_bc"),
    "real execute": Command("run a plan file on the Piper arm through its safety limits (a dry run by default)",
                            "hiwe.commands.real:RealExecuteConfig", "hiwe.commands.real:cmd_real_execute"),
    "real run": Command("one episode on the real cell: camera, pointer, planner, the Piper (a dry run by default)",
                        "hiwe.commands.real:RealRunConfig", "hiwe.commands.real:cmd_real_run"),
    "real calibrate": Command("eye-to-hand calibration: poses with the board on the gripper -> the cell file",
                              "hiwe.commands.real:RealCalibrateConfig", "hiwe.commands.real:cmd_real_calibrate"),
    "real twin": Command("the four real-cell tasks on the cell's MuJoCo twin (dry runs executed and judged)",
                         "hiwe.commands.real_twin:RealTwinConfig", "hiwe.commands.real_twin:cmd_real_twin"),
    "real record": Command("record RealSense frames to a directory the replay camera plays back",
                           "hiwe.commands.real:RealRecordConfig", "hiwe.commands.real:cmd_real_record"),
    "train data-scaling": Command("the data-scaling study: demonstrations -> policies -> success vs. demos (resumable)",
                                  "hiwe.bc.study:DataScalingConfig", "hiwe.bc.study:cmd_data_scaling"),
}


def _load(target: str) -> Any:
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def usage() -> str:
    """The top-level help: every command with its help line."""
    w = max(len(n) for n in COMMANDS)
    lines = ["usage: hiwe <command> [options]   (hiwe <command> --help lists its options)", "", "commands:"]
    lines += [f"  {name.ljust(w)}  {c.help}" for name, c in COMMANDS.items()]
    return "\n".join(lines)


def parse_command(argv: Sequence[str]) -> tuple[str, Any]:
    """``(command, its configuration)`` from ``argv`` (without the program name), as ``hiwe`` would run it.

    Raises:
        ConfigError: an unknown command, or bad options (one line naming the flag).
    """
    if not argv:
        raise ConfigError(f"give a command: {', '.join(COMMANDS)}")
    name, rest = argv[0], list(argv[1:])
    if name not in COMMANDS and rest and f"{name} {rest[0]}" in COMMANDS:  # two-word commands: hiwe train pointer
        name, rest = f"{name} {rest[0]}", rest[1:]
    if name not in COMMANDS:
        raise ConfigError(f"unknown command {name!r}; valid: {', '.join(COMMANDS)}")
    cls = _load(COMMANDS[name].config)
    method = [a == "--method" or a.startswith("--method=") for a in rest]
    renamed = any(method) and "policy" in getattr(cls, "__dataclass_fields__", {})
    if renamed:  # --method NAME is --policy NAME
        rest = [("--policy" + a[len("--method"):]) if m else a for a, m in zip(rest, method)]
    try:
        return name, parse(cls, rest, prog=f"hiwe {name}", description=(cls.__doc__ or "").strip())
    except ConfigError as e:
        if renamed:  # said with the flag the user typed
            raise ConfigError(str(e).replace("--policy", "--method")) from None
        raise


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hiwe`` command; returns the exit status (2 for bad input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    name = " ".join(argv[:2]) if " ".join(argv[:2]) in COMMANDS else argv[0] if argv else ""
    try:
        name, cfg = parse_command(argv)
        return _load(COMMANDS[name].run)(cfg)
    except (ConfigError, HiWEError) as e:
        print(f"hiwe{' ' + name if name in COMMANDS else ''}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
