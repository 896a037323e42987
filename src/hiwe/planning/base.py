"""The planner contract and the planner registry.

A planner turns a :class:`hiwe.types.SceneDescription` (named 3D points in the world frame = robot base frame,
metres; obstacles; workspace; gripper state; instruction) into a :class:`hiwe.types.Plan`. Every planner, an
LLM backend or the scripted ``rules`` baseline, produces its plan through :func:`hiwe.planning.protocol.parse_plan`,
so that they are validated by the same rules.

Registry: one dict, planner name -> ``"module:Class"``, so that looking a planner up imports only its own module
(``import hiwe.planning`` stays light, and a backend's optional dependencies are imported only when it is
made). Built-in planners are declared in :data:`PLANNERS` and decorated with :func:`register_planner` in their
module (the decorator checks that both agree); planners outside this package register by being decorated, once
their module is imported.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from hiwe.errors import ConfigError
from hiwe.planning.config import PlannerConfig
from hiwe.registry import Registry
from hiwe.types import Plan, SceneDescription


class Planner(ABC):
    """Turns a scene description into a plan.

    Subclasses take their options as keyword arguments of ``__init__`` (so that :func:`make_planner` and configs can
    pass them) and must not touch the simulator: the scene description is all they see.
    """

    #: the registry name (set by :func:`register_planner`).
    name: str = ""
    #: True when :meth:`plan` reads the pointed image too: the agent then passes an :class:`~hiwe.types.ImageScene`
    #: (the scene plus the first pointed camera's view); otherwise a plain :class:`~hiwe.types.SceneDescription`.
    reads_image: bool = False

    @classmethod
    def from_config(cls, config: object | None) -> Planner:
        """Construct from the backend's own config section (:mod:`hiwe.planning.config`): its fields are the
        keyword arguments of ``__init__``; None (a backend without a section) constructs with the defaults."""
        if config is None:
            return cls()
        return cls(**{f.name: getattr(config, f.name) for f in dataclasses.fields(config)})  # type: ignore[arg-type]

    @abstractmethod
    def plan(self, scene: SceneDescription, *, rng: np.random.Generator | None = None) -> Plan:
        """Plan for ``scene.instruction`` in ``scene``.

        Args:
            scene: the scene description (world frame = robot base frame, metres).
            rng: randomness for sampling planners (the episode's generator); deterministic planners ignore it.

        Returns:
            A plan validated by :func:`hiwe.planning.protocol.parse_plan` against ``scene.workspace`` and the scene's
            object names (at most 20 waypoints).

        Raises:
            hiwe.errors.PlanningError: no valid plan (unparseable answer, unknown instruction, target out of reach...).
        """


#: The planner registry (the project's one mechanism, :class:`hiwe.registry.Registry`): name -> "module:Class"
#: for the planners in this package; planners elsewhere register by being decorated with :func:`register_planner`.
PLANNERS = Registry("planner")
PLANNERS.add("rules", "hiwe.planning.rules:RulesPlanner")
PLANNERS.add("openai", "hiwe.planning.openai_chat:OpenAIPlanner")
PLANNERS.add("hf", "hiwe.planning.hf:HFPlanner")

P = TypeVar("P", bound=type[Planner])


def register_planner(name: str) -> Callable[[P], P]:
    """Class decorator: register a :class:`Planner` subclass under ``name``.

    Raises:
        ConfigError: ``name`` is taken by another class, or the class is not a Planner.
    """

    def deco(cls: P) -> P:
        if not (isinstance(cls, type) and issubclass(cls, Planner)):
            raise ConfigError(f"register_planner({name!r}): {cls!r} is not a Planner subclass")
        PLANNERS.add(name, cls)
        cls.name = name
        return cls

    return deco


def available_planners() -> list[str]:
    """The registered planner names, sorted."""
    return PLANNERS.names()


def planner_class(name: str) -> type[Planner]:
    """The class registered as ``name`` (imports its module).

    Raises:
        UnknownNameError: no planner of that name; the message lists the valid ones.
        ConfigError: the registered class is not decorated with ``@register_planner(name)``.
    """
    cls = PLANNERS.get(name)
    if getattr(cls, "name", None) != name:
        raise ConfigError(f"{cls.__module__}:{cls.__qualname__} is declared as planner {name!r} but is not "
                          f"decorated @register_planner({name!r})")
    return cls


def make_planner_from_config(config: PlannerConfig) -> Planner:
    """The planner ``config.backend`` names, built from its own section of ``config`` by
    :meth:`Planner.from_config`.

    Raises:
        UnknownNameError: unknown backend (the message lists the valid ones).
        ConfigError: a bad option of that backend.
    """
    return planner_class(config.backend).from_config(config.backend_config())


def make_planner(name: str, **options: object) -> Planner:
    """Construct the planner registered as ``name`` with keyword ``options``.

    Raises:
        UnknownNameError: unknown planner name (the message lists the valid ones).
        ConfigError: an option the planner does not take (the message lists those it takes).
    """
    planner_class(name)
    return PLANNERS.make(name, **options)
