"""The planning stage (3DLLM): a scene description in, a validated plan of waypoints and gripper commands out.

- :mod:`hiwe.planning.base`: the :class:`Planner` contract and the registry (``make_planner("rules")``).
- :mod:`hiwe.planning.protocol`: the plan text/JSON protocol, its parser and writers (``parse_plan``).
- :mod:`hiwe.planning.prompt`: the textual 3D scene and the chat messages for language-model planners.
- :mod:`hiwe.planning.rules`: the scripted, non-LLM baseline planner ``rules``.
- :mod:`hiwe.planning.llm`: the 3DLLM planner (prompt, answer parsing, validation with feedback and retry, ablations)
  shared by the language-model backends :mod:`hiwe.planning.openai_chat` (``openai``: any OpenAI-compatible chat
  endpoint) and :mod:`hiwe.planning.hf` (``hf``: a local transformers model); :mod:`hiwe.planning.cache`: their
  response cache; :mod:`hiwe.planning.image2d`: the ``2d`` ablation (plan in image coordinates, then lift).

Only the light registry is imported here; planners are imported when made.
"""

from hiwe.planning.base import (
    Planner,
    available_planners,
    make_planner,
    make_planner_from_config,
    planner_class,
    register_planner,
)

__all__ = [
    "Planner",
    "available_planners",
    "make_planner",
    "make_planner_from_config",
    "planner_class",
    "register_planner",
]
