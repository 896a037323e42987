"""The planning stage (3DLLM): a scene description in, a validated plan of waypoints and gripper commands out.

- :mod:`hiwe.planning.base`: the :class:`Planner` contract and the registry (``make_planner("rules")``).
- :mod:`hiwe.planning.protocol`: the plan text/JSON protocol, its parser and writers (``parse_plan``).
- :mod:`hiwe.planning.prompt`: the textual 3D scene and the chat messages for language-model planners.
- :mod:`hiwe.planning.rules`: the scripted, non-LLM baseline planner ``rules``.

Only the light registry is imported here; planners are imported when made.
"""

from hiwe.planning.base import Planner, available_planners, make_planner, planner_class, register_planner

__all__ = ["Planner", "available_planners", "make_planner", "planner_class", "register_planner"]
