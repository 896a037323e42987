"""Named presets for the paper's tables: each one a set of *variants* (table rows) and the paper's tasks.

A variant is a label and dotted overrides of the agent configuration (``{"hgm.use_rgb": False}``), applied on top
of the run's own agent options (so ``--preset hgm-ablation --pointer.backend X`` runs every row with pointer X; a
variant's own overrides win). An override naming an option this installation does not have, or a backend that is
not registered, is a :class:`~hiwe.errors.ConfigError` before anything runs: a preset never silently runs the
default in place of the ablation it names.

=====================  ==========================================  ==========================================
preset                 rows                                        tasks (the paper's)
=====================  ==========================================  ==========================================
``main``               HiWE (the run's own options)                all registered tasks (Table 1)
``planner-ablation``   3DLLM-2D, 3DLLM-1point, 3DLLM w/o obstacle,  take_umbrella, put_block (Table 3DLLM)
                       3DLLM
``hgm-ablation``       HGM w/o rgb, w/o 3D point, w/o filter-C,     play_jenga, take_umbrella (Table HGM)
                       w/o filter-N, HGM
``pointer-ablation``   one row per registered pointer backend      all registered tasks
``baselines``          HiWE, CaP, VoxPoser (``--method``; the       all registered tasks (Table 1's rows)
                       baselines need an LLM planner backend)
=====================  ==========================================  ==========================================

Presets register in :data:`PRESETS` (the project's one registry mechanism); a third party adds its own with
``PRESETS.add("mine", Preset(...))``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from hiwe.config import check_sections, set_path, to_dict
from hiwe.errors import ConfigError
from hiwe.eval.config import EvalConfig, config_hash
from hiwe.pipeline import AgentConfig
from hiwe.registry import Registry

VariantSpec = tuple[str | None, dict]  # (row label, or None to label it from its configuration; overrides)


@dataclass(frozen=True)
class Variant:
    """One row of a table: a label and the full agent configuration.

    Attributes:
        name: the row label ("HGM w/o rgb").
        agent: the agent configuration.
        overrides: the dotted overrides that made it from the run's base configuration.
        grasp_mode: the world's grasp mode (``friction`` or ``attach``).
    """

    name: str
    agent: AgentConfig
    overrides: dict
    grasp_mode: str = "friction"

    @property
    def config_hash(self) -> str:
        """The hash under which this variant's episodes are stored."""
        return config_hash(self.agent, self.grasp_mode)


@dataclass(frozen=True)
class Preset:
    """A paper table.

    Attributes:
        name: registry name.
        description: which table, in a line.
        tasks: the paper's tasks for it (empty = every registered task).
        variants: (label, dotted overrides) rows, or a function returning them (rows derived from a registry).
    """

    name: str
    description: str
    tasks: tuple[str, ...]
    variants: tuple[VariantSpec, ...] | Callable[[], tuple[VariantSpec, ...]]

    def rows(self) -> tuple[VariantSpec, ...]:
        """The (label, overrides) rows."""
        return tuple(self.variants() if callable(self.variants) else self.variants)


# The planner options of the 3DLLM ablations: the ``ablation`` field of the selected LLM backend's section
# (:class:`hiwe.planning.config.LLMPlannerConfig`: none | 2d | one_point | no_obstacles). The ``rules`` planner has
# no such field, so these variants fail with a ConfigError naming it (rather than running the full planner under
# an ablation's name); if the option is renamed, change it here only.
PLANNER_2D = {"planner.ablation": "2d"}
PLANNER_ONE_POINT = {"planner.ablation": "one_point"}
PLANNER_NO_OBSTACLES = {"planner.ablation": "no_obstacles"}


def _pointer_rows() -> tuple[VariantSpec, ...]:
    from hiwe.perception import POINTERS

    return tuple((f"pointer {name}", {"pointer.backend": name}) for name in POINTERS.names())


PRESETS = Registry("preset")
PRESETS.add("main", Preset("main", "Table 1: zero-shot success on every task", (), ((None, {}),)))
PRESETS.add("planner-ablation", Preset(
    "planner-ablation", "Table 3DLLM: what the planner needs (2D, one point, no obstacles)",
    ("take_umbrella", "put_block"),
    (("3DLLM-2D", PLANNER_2D), ("3DLLM-1point", PLANNER_ONE_POINT), ("3DLLM w/o obstacle", PLANNER_NO_OBSTACLES),
     ("3DLLM", {})),
))
PRESETS.add("hgm-ablation", Preset(
    "hgm-ablation", "Table HGM: RGB, 3D points, collision filter, nearest-centre rule",
    ("play_jenga", "take_umbrella"),
    (("HGM w/o rgb", {"hgm.use_rgb": False}), ("HGM w/o 3D point", {"hgm.use_points": False}),
     ("HGM w/o filter-C", {"hgm.collision_filter": False}), ("HGM w/o filter-N", {"hgm.selection": "random"}),
     ("HGM", {})),
))
#: The sensor-only world and each simulated sensor fault (issue 11's table), beside the PRIVILEGED simulator world.
SENSOR = {"world.backend": "sensor"}
PRESETS.add("world", Preset(
    "world", "world models: the PRIVILEGED simulator world, the sensor-only world, and the sensor world under each "
    "sensor fault", (),
    (("simulator world (PRIVILEGED)", {"world.backend": "simulator"}), ("sensor-only world", SENSOR),
     ("sensor: depth noise k=0.003/m", SENSOR | {"sensors.depth_noise_k": 0.003}),
     ("sensor: edge dropout 0.5", SENSOR | {"sensors.edge_dropout": 0.5}),
     ("sensor: dark+specular dropout 0.5", SENSOR | {"sensors.dark_dropout": 0.5, "sensors.specular_dropout": 0.5}),
     ("sensor: left_shoulder camera lost", SENSOR | {"sensors.drop_camera": "left_shoulder"}),
     ("sensor: calibration 5 mm / 0.5 deg", SENSOR | {"sensors.extrinsic_mm": 5.0, "sensors.extrinsic_deg": 0.5})),
))
#: Table 1's comparison rows (docs/baselines.md); each row labelled by :func:`_diff_label` with its PRIVILEGED inputs.
PRESETS.add("baselines", Preset(
    "baselines", "Table 1's rows: HiWE, Code-as-Policies and VoxPoser on the same tasks, seeds and language model "
    "(CaP and VoxPoser read PRIVILEGED object states / segmentation)", (),
    ((None, {"policy": "hiwe"}), (None, {"policy": "cap"}), (None, {"policy": "voxposer"})),
))
PRESETS.add("pointer-ablation", Preset(
    "pointer-ablation", "pointers: one row per registered pointer backend (oracle = PRIVILEGED upper bound)",
    (), _pointer_rows,
))


def apply_overrides(base: AgentConfig, overrides: dict, *, what: str = "override") -> AgentConfig:
    """``base`` with dotted ``overrides`` set (:func:`hiwe.config.set_path`: a stage option may name a field of
    the stage's selected backend, ``planner.ablation``); an option that does not exist is a ConfigError naming it.
    """
    agent = base
    try:
        for dotted, value in overrides.items():
            agent = set_path(agent, dotted, value, what=what)
    except ConfigError as e:
        msg = str(e)
        raise ConfigError(msg if msg.startswith(what) else f"{what}: {msg}") from None
    return agent


#: How result tables name the offline defaults, so that no table passes them off as perception or an LLM.
_PRIVILEGED_POINTERS = {"oracle": "oracle pointer (PRIVILEGED)"}
_SCRIPTED_PLANNERS = {"rules": "rules planner (scripted)"}
_WORLDS = {"simulator": "simulator world (PRIVILEGED)", "sensor": "sensor-only world"}


#: How tables and ``hiwe presets`` name each method.
METHOD_LABELS = {"hiwe": "HiWE", "bc": "BC keyframe policy", "cap": "CaP", "voxposer": "VoxPoser",
                 "robopoint": "RoboPoint-style"}
#: The methods whose language model writes programs (they need an LLM planner backend).
PROGRAM_METHODS = ("cap", "voxposer")
#: The option groups each method reads; a row's label lists the differences from the defaults in these only.
_USED = {"hiwe": ("pointer.", "planner.", "hgm.", "motion.", "world.", "sensors."),
         "cap": ("planner.", "program.", "motion."), "voxposer": ("planner.", "program.", "motion."),
         "robopoint": ("pointer.", "motion.", "world.", "sensors.")}


def _diff_label(agent: AgentConfig) -> str:
    """The method and its inputs, PRIVILEGED ones named, plus the options it reads that differ from the defaults,
    e.g. ``HiWE: oracle pointer (PRIVILEGED) + rules planner (scripted) + sensor-only world [hgm.use_rgb=False]``
    or ``CaP: openai planner writing programs over simulator object states (PRIVILEGED)``."""

    def flat(d: dict, prefix: str = "") -> dict:
        out = {}
        for k, v in d.items():
            out.update(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
        return out

    if agent.policy == "bc":  # no pointer, planner or world model runs: the trained policy and its motion checks
        return (f"BC keyframe policy ({agent.checkpoint}; motions checked against the simulator scene: PRIVILEGED)"
                + (f" [max_keyframes={agent.max_keyframes}]" if agent.max_keyframes != AgentConfig.max_keyframes
                   else ""))
    now, default = flat(to_dict(agent)), flat(to_dict(AgentConfig()))
    named = ("pointer.backend", "planner.backend", "world.backend")
    used = _USED[agent.policy]
    diffs = [f"{k}={v}" for k, v in now.items()
             if default.get(k) != v and k not in named and k.startswith(used)]
    p, b = agent.pointer.backend, agent.planner.backend
    pointer, planner = _PRIVILEGED_POINTERS.get(p, f"{p} pointer"), _SCRIPTED_PLANNERS.get(b, f"{b} planner")
    world = _WORLDS[agent.world.backend]
    inputs = {"cap": f"{planner} writing programs over simulator object states (PRIVILEGED)",
              "voxposer": f"{planner} composing value maps over simulator segmentation (PRIVILEGED)",
              "robopoint": f"{pointer} + fixed primitive + {world}"}.get(agent.policy,
                                                                         f"{pointer} + {planner} + {world}")
    head = f"{METHOD_LABELS[agent.policy]}: {inputs}"
    return head + (f" [{', '.join(diffs)}]" if diffs else "")


def resolve_variants(cfg: EvalConfig) -> list[Variant]:
    """The run's variants: the preset's rows over the run's agent options, or the run's options alone.

    Raises:
        ConfigError: unknown preset, a variant filter naming no row, an override this installation cannot honour,
            or an unregistered pointer / planner backend.
    """
    base = cfg.agent()
    if cfg.preset is None:
        if cfg.variants:
            raise ConfigError("--variants selects rows of a preset; give --preset too")
        variants = [Variant(cfg.name or _diff_label(base), base, {}, cfg.grasp_mode)]
    else:
        preset: Preset = PRESETS.get(cfg.preset)
        rows = preset.rows()
        if cfg.variants:
            known = [n for n, _ in rows]
            missing = [v for v in cfg.variants if v not in known]
            if missing:
                raise ConfigError(f"preset {preset.name!r} has no variant(s) {missing}; its variants: {known}")
            rows = tuple(r for r in rows if r[0] in cfg.variants)
        variants = []
        for name, ov in rows:
            agent = apply_overrides(base, ov, what=f"preset {preset.name!r} variant {name!r}")
            variants.append(Variant(name if name is not None else _diff_label(agent), agent, ov, cfg.grasp_mode))
    for v in variants:
        _check_backends(v)
        v.agent.check_suite(cfg.suite)
    check_sections([v.agent.pointer for v in variants], "pointer")  # a section no variant selects is a mistake
    check_sections([v.agent.planner for v in variants], "planner")
    return variants


def _check_backends(v: Variant) -> None:
    from hiwe.baselines.program_planner import require_language_model
    from hiwe.perception import POINTERS
    from hiwe.planning.base import planner_class

    try:
        POINTERS.get(v.agent.pointer.backend)
        cls = planner_class(v.agent.planner.backend)
        if v.agent.policy in PROGRAM_METHODS:
            require_language_model(v.agent.policy, cls, v.agent.planner.backend)
    except ConfigError as e:
        raise ConfigError(f"variant {v.name!r}: {e}") from None


def resolve_tasks(cfg: EvalConfig) -> list[str]:
    """The run's tasks: ``--tasks`` (``all`` = every task of the run's suite), else the preset's, else all.

    Raises:
        UnknownNameError: a task that is not in the suite (the message lists the suite's tasks).
    """
    from hiwe.errors import UnknownNameError
    from hiwe.suites import SUITES

    known = SUITES.get(cfg.suite).tasks()
    names: tuple[str, ...] = cfg.tasks or ()
    from_preset = not names and cfg.preset is not None
    if from_preset:
        if cfg.suite != "hiwe":
            raise ConfigError(f"preset {cfg.preset!r} runs HiWE's own tasks; with suite {cfg.suite!r} choose tasks "
                              f"with --tasks ({', '.join(known)})")
        names = PRESETS.get(cfg.preset).tasks
    if not names or list(names) == ["all"]:
        return list(known)
    out: list[str] = []
    for n in names:
        if n == "all":
            raise ConfigError("'all' cannot be combined with task names")
        if n not in known:
            if from_preset:
                raise ConfigError(f"preset {cfg.preset!r} runs the paper's task {n!r}, which is not registered here "
                                  f"(registered: {', '.join(known)}); choose tasks with --tasks")
            raise UnknownNameError("task", n, list(known))
        if n not in out:
            out.append(n)
    return out
