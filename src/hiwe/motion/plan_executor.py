"""Execute a validated :class:`~hiwe.types.Plan` on the simulated arm: IK + path planning + execution per step.

The same function runs the agent's plans and the tasks' scripted reference solutions, so both go through one
motion stack. Waypoints without an orientation keep the current one; ``linear`` waypoints follow a straight TCP
line (contacts with movable objects allowed) and fall back to a joint-space path, recorded, when the line
crosses a joint limit or singularity.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from typing import Any, Protocol

import mujoco
import numpy as np

from hiwe.errors import ConfigError, MotionError
from hiwe.geometry.rotations import gripper_rotation, pose
from hiwe.motion.collision import CollisionChecker
from hiwe.motion.executor import actuate_gripper, execute_trajectory, hold
from hiwe.motion.ik import solve_ik
from hiwe.motion.planner import plan_joint_path, plan_linear_path
from hiwe.sim.world import World
from hiwe.types import GripperCommand, Plan


@dataclass
class MotionConfig:
    """Motion generation and execution."""

    max_joint_speed: float = 1.0
    """rad/s"""
    rrt_timeout_s: float = 2.0
    """RRTConnect time limit per segment, s"""
    hold_s: float = 0.0
    """simulated seconds the arm holds still after each motion and gripper action (hiwe collect sets it so that
    recorded frames see the arm at rest at every waypoint, as RLBench's demonstrations pause)"""

    def __post_init__(self) -> None:
        if self.hold_s < 0:
            raise ConfigError(f"--motion.hold_s must be >= 0, got {self.hold_s}")
        if not (self.max_joint_speed > 0 and self.rrt_timeout_s > 0):
            raise ConfigError(f"--motion.max_joint_speed and --motion.rrt_timeout_s must be > 0, got "
                              f"{self.max_joint_speed} and {self.rrt_timeout_s}")


class MotionScene(Protocol):
    """What the motions of a plan are checked against, and how the scene's picture follows the gripper."""

    def kinematics(self, world: World) -> mujoco.MjModel:
        """The model IK and straight-line moves compute the arm's kinematics with (robot joints and TCP site)."""

    def robot_spec(self, world: World) -> Any:
        """The joint, site and body names of the robot in :meth:`kinematics`' model (a ``RobotSpec``)."""

    def checker(self, world: World, *, linear: bool) -> Any:
        """A checker (``is_valid``, ``is_segment_valid``, ``is_path_valid``, ``collisions``, ``q_snapshot``,
        ``world.joint_limits``) for the next motion from the arm's current state; ``linear`` motions (grasp
        approaches, pushes, presses) may touch the task's objects."""

    def gripper_moved(self, world: World, opened: bool, grasped: str | None) -> None:
        """The gripper has just opened or closed (``grasped``: the object of the last grasp waypoint, if any)."""


class SimulatorScene:
    """PRIVILEGED: every motion checked against a MuJoCo copy of the true scene
    (:class:`~hiwe.motion.collision.CollisionChecker`; held objects from true contacts)."""

    def kinematics(self, world: World) -> mujoco.MjModel:
        return world.model

    def robot_spec(self, world: World) -> Any:
        return world.robot

    def checker(self, world: World, *, linear: bool) -> CollisionChecker:
        return CollisionChecker(world, ignore_movable=linear)

    def gripper_moved(self, world: World, opened: bool, grasped: str | None) -> None:
        return None


def execute_plan(
    world: World,
    plan: Plan,
    config: MotionConfig | None = None,
    *,
    rng: np.random.Generator,
    timer: Callable[[str], AbstractContextManager] | None = None,
    on_step: Callable[[World], None] | None = None,
    frame_every: int = 25,
    segments: list[dict] | None = None,
    scene: MotionScene | None = None,
    paths: list[dict] | None = None,
) -> list[dict]:
    """Run every step of ``plan`` on ``world``.

    Args:
        world: the simulated world (its arm moves; physics advances).
        plan: a validated plan (world frame, metres).
        config: speeds and planning budgets.
        rng: IK restarts and RRTConnect seeds come from it (the episode's generator).
        timer: ``timer(key)`` context manager accumulating wall time under ``motion_plan`` / ``motion_execute``.
        on_step: called every ``frame_every`` physics steps (video frames).
        segments: list to append one record per step to (kept even when a step raises).
        scene: what each motion is checked against (:class:`MotionScene`); default: the PRIVILEGED MuJoCo copy
            of the true scene (:class:`~hiwe.motion.collision.CollisionChecker`), the robot's kinematics from the
            world's model.
        paths: list to append ``{"step": k (1-based), "t_start": simulated time (s), "q": (T, 7) rad}`` to for each
            joint path before it is executed (recordings draw them).

    Returns:
        The per-step records: planner used, path length, TCP error (m), plan and execution times.

    Raises:
        MotionError (IKError, MotionPlanningError, ExecutionError): the step that failed; earlier steps ran.
    """
    cfg = config or MotionConfig()
    tm = timer or (lambda _key: nullcontext())
    segments = [] if segments is None else segments
    scene = scene or SimulatorScene()
    kin, names = scene.kinematics(world), scene.robot_spec(world)
    grasped: str | None = None  # the object of the last grasp waypoint, until the gripper closes on it
    for k, step in enumerate(plan.steps):
        if isinstance(step, GripperCommand):
            opening = step == GripperCommand.OPEN
            with tm("motion_execute"):
                actuate_gripper(world, opening, on_step=on_step, frame_every=frame_every)
                hold(world, cfg.hold_s, on_step=on_step, frame_every=frame_every)
            segments.append({"step": k + 1, "gripper": step.value, "width": round(world.finger_width(), 4)})
            with tm("motion_plan"):
                scene.gripper_moved(world, opening, grasped)
            grasped = None
            continue
        grasped = step.grasp or grasped
        T = world.tcp_pose()
        R = T[:3, :3] if step.approach is None else gripper_rotation(step.approach, step.yaw_deg or 0.0)
        target = pose(R, step.position)
        t_plan = time.perf_counter()
        fallback = ""
        with tm("motion_plan"):
            checker = scene.checker(world, linear=step.linear)
            traj = None
            if step.linear:
                try:
                    traj = plan_linear_path(kin, checker, world.q, target, robot=names)
                except MotionError as e:
                    fallback = f"linear move not followable ({e}); joint-space path used"
            if traj is None:
                q_goal = solve_ik(kin, target, world.q, rng=rng, allow_flip=True, is_valid=checker.is_valid,
                                  robot=names)
                traj = plan_joint_path(checker, world.q, q_goal, timeout_s=cfg.rrt_timeout_s,
                                       seed=int(rng.integers(2**31)))
        t_plan = time.perf_counter() - t_plan
        t_exec, sim0 = time.perf_counter(), world.data.time
        if paths is not None:
            paths.append({"step": k + 1, "t_start": float(sim0), "q": np.array(traj.q)})
        with tm("motion_execute"):
            execute_trajectory(world, traj, max_joint_speed=cfg.max_joint_speed, on_step=on_step,
                               frame_every=frame_every)
            hold(world, cfg.hold_s, on_step=on_step, frame_every=frame_every)
        err = float(np.linalg.norm(world.tcp_pose()[:3, 3] - step.position))
        segments.append({
            "step": k + 1, "planner": traj.planner, "n": len(traj.q), "tcp_error_m": round(err, 4),
            "plan_s": round(t_plan, 4), "exec_wall_s": round(time.perf_counter() - t_exec, 4),
            "exec_sim_s": round(world.data.time - sim0, 4),
        } | ({"fallback": fallback} if fallback else {}))
    return segments
