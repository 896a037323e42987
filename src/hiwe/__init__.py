"""hiwe: HiWE, point-based zero-shot robot manipulation, in MuJoCo.

PointVLM (image + instruction -> named image points) -> depth lifting (named 3D points in the robot base frame)
-> 3DLLM (scene text -> <= 20 waypoints with gripper commands) -> HGM (grasp poses from the RGB-D cloud) ->
motion (IK + OMPL) -> task check. Importing this package loads nothing heavy; each stage lives in its own
subpackage, and backends are found through registries (:mod:`hiwe.registry`).

Offscreen rendering: when ``MUJOCO_GL`` is unset and there is no display, importing ``hiwe`` sets it to ``egl``
(software Mesa EGL works on a CPU-only machine). MuJoCo reads it when first imported, so import ``hiwe`` first,
or set ``MUJOCO_GL`` yourself (``egl``, ``osmesa``, ``glfw``).
"""

import os as _os

if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"
