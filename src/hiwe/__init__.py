"""hiwe: HiWE, point-based zero-shot robot manipulation, in MuJoCo.

PointVLM (image + instruction -> named image points) -> depth lifting (named 3D points in the robot base frame)
-> 3DLLM (scene text -> <= 20 waypoints with gripper commands) -> HGM (grasp poses from the RGB-D cloud) ->
motion (IK + OMPL) -> task check. Importing this package loads nothing heavy; each stage lives in its own
subpackage, and backends are found through registries (:mod:`hiwe.registry`).
"""

__version__ = "0.1.0"
