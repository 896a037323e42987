"""The task contract: a few hooks, as in ManiSkill / RLBench.

A task

- adds its objects to the world (:meth:`Task.build`), each object an *entity* with a name ("red block",
  "target") that the oracle pointer, the segmentation and the scene description all use;
- places them for an episode from the episode's random generator (:meth:`Task.initialize_episode`);
- samples its instruction (:meth:`Task.sample_instruction`);
- judges the outcome from simulator state (:meth:`Task.evaluate`): named predicates, success when all hold, and a
  reason (:class:`hiwe.outcome.Evaluation`; :meth:`Evaluation.judge` builds one from the checks below).

``relevant_objects`` are the entities an ideal pointer should point at; only the *oracle* pointer reads them
(privileged information, named as such).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np

from hiwe.geometry.rotations import yaw_quat
from hiwe.outcome import Evaluation
from hiwe.planning.protocol import move_line
from hiwe.sim.world import World, WorldBuilder
from hiwe.types import Plan, Workspace

#: One success condition: (predicate name, whether it holds, what to say when it does not).
Check = tuple[str, bool, str]


@dataclass(frozen=True)
class BoxObject:
    """A box-shaped entity. Sizes are full edge lengths in metres; mass in kg; rgba in [0, 1]."""

    name: str
    size: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    mass: float = 0.1
    free: bool = True
    collides: bool = True
    graspable: bool = False
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)


class Task:
    """Base class. Subclasses set the class attributes and implement the hooks.

    Class attributes:
        name: registry name.
        instructions: every instruction variant (``{color}`` is filled per episode where present).
        relevant_objects: entities an ideal pointer points at (read by the oracle pointer only).
    """

    name: ClassVar[str] = ""
    instructions: ClassVar[tuple[str, ...]] = ()
    relevant_objects: ClassVar[tuple[str, ...]] = ()

    def build(self, builder: WorldBuilder) -> None:
        """Add the task's bodies to the world spec (poses are set per episode)."""
        raise NotImplementedError

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        """Place the objects for an episode; called after the robot is reset."""
        raise NotImplementedError

    def evaluate(self, world: World) -> Evaluation:
        """Judge the current state: named predicates (success when all hold), the reason of what failed, and
        measured extras (stored with the episode)."""
        raise NotImplementedError

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED scripted solution from the true object poses (proof that the task is solvable).

        Written in the plan protocol and executed by the same motion stack as the agent's plans
        (:func:`hiwe.tasks.reference.run_reference`). Never used by the agent.
        """
        raise NotImplementedError(f"task {self.name} has no reference solution")

    @staticmethod
    def plan_from_lines(lines: list[str]) -> Plan:
        """Parse protocol lines (``move x y z approach=down yaw=..``, ``open``, ``close``) into a validated Plan."""
        from hiwe.planning.protocol import parse_plan

        return parse_plan("\n".join(lines), Workspace())

    @staticmethod
    def pick_lines(g: np.ndarray, yaw: float, above_z: float, lift_z: float) -> list[str]:
        """A reference plan's top-down pick, in the one plan writer's lines: open; above the grasp ``g`` at
        height ``above_z``; straight down to ``g``; close; straight up to ``lift_z`` (world frame, metres; the
        finger yaw in degrees)."""
        return [
            "open",
            move_line((g[0], g[1], above_z), approach="down", yaw=yaw, yaw_decimals=2),
            move_line(g, approach="down", yaw=yaw, linear=True, yaw_decimals=2),
            "close",
            move_line((g[0], g[1], lift_z), linear=True),
        ]

    @staticmethod
    def place_lines(t: np.ndarray, carry_z: float, release_z: float, retreat_z: float) -> list[str]:
        """A reference plan's put-down over ``t``: across at height ``carry_z``, straight down to ``release_z``,
        open, straight up to ``retreat_z`` (world frame, metres)."""
        return [
            move_line((t[0], t[1], carry_z)),
            move_line((t[0], t[1], release_z), linear=True),
            "open",
            move_line((t[0], t[1], retreat_z), linear=True),
        ]

    @staticmethod
    def top_down_yaw(box_yaw: float) -> float:
        """Degrees, for a top-down grasp closing across the faces of a box turned ``box_yaw`` rad about z.

        With approach ``down`` the fingers close along (sin a, cos a, 0) (see
        :func:`hiwe.geometry.rotations.gripper_rotation`); the box's faces are normal to (cos t, sin t) and
        (-sin t, cos t). Returns the equivalent yaw of smallest magnitude (boxes are 90-degree symmetric).
        """
        a = 90.0 - np.rad2deg(box_yaw)
        return float((a + 45.0) % 90.0 - 45.0)

    def sample_instruction(self, rng: np.random.Generator) -> str:
        """One of :attr:`instructions`, chosen by ``rng``."""
        return str(self.instructions[int(rng.integers(len(self.instructions)))])

    # --- helpers for subclasses ---------------------------------------------------------------------------
    @staticmethod
    def add_box(builder: WorldBuilder, obj: BoxObject) -> None:
        """Add a box entity: a free body (dynamic) or a mocap body (static, placed per episode)."""
        body = builder.add_body(obj.name, pos=[0.4, 0.0, obj.size[2] / 2], mocap=not obj.free)
        if obj.free:
            body.add_freejoint(name=f"obj/{obj.name}/free")
        geom = body.add_geom(
            name=f"obj/{obj.name}/geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[s / 2 for s in obj.size],
            rgba=list(obj.rgba), mass=obj.mass, friction=list(obj.friction), condim=4 if obj.free else 3,
        )
        if not obj.collides:
            geom.contype = 0
            geom.conaffinity = 0
        if obj.graspable:
            builder.set_graspable(obj.name)

    @staticmethod
    def place(world: World, entity: str, pos: np.ndarray, yaw: float = 0.0) -> None:
        """Put entity ``entity``'s (first) body at ``pos`` (world, metres) with ``yaw`` (radians about z)."""
        m, d = world.model, world.data
        body = m.body(f"obj/{entity}/0")
        quat = yaw_quat(yaw)
        if body.mocapid[0] >= 0:
            d.mocap_pos[body.mocapid[0]] = pos
            d.mocap_quat[body.mocapid[0]] = quat
        else:
            j = m.body_jntadr[body.id]
            a, v = m.jnt_qposadr[j], m.jnt_dofadr[j]
            d.qpos[a : a + 3] = pos
            d.qpos[a + 3 : a + 7] = quat
            d.qvel[v : v + 6] = 0.0

    @staticmethod
    def yaw_of(world: World, entity: str) -> float:
        """Yaw (radians about z) of entity ``entity``'s first body."""
        R = Task.pose_of(world, entity)[1]
        return float(np.arctan2(R[1, 0], R[0, 0]))

    @staticmethod
    def pose_of(world: World, entity: str) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), rotation (3, 3)) of entity ``entity``'s first body, world frame."""
        bid = world.model.body(f"obj/{entity}/0").id
        return world.data.xpos[bid].copy(), world.data.xmat[bid].reshape(3, 3).copy()

    @staticmethod
    def is_held(world: World, entity: str) -> bool:
        """True when the robot holds ``entity``: welded to the hand (attach mode) or touched by a robot geom."""
        if world.attached == entity:
            return True
        eid, d = int(world.entity_ids[entity]), world.data
        return any({int(world.geom_entity[c.geom1]), int(world.geom_entity[c.geom2])} == {1, eid}
                   for c in d.contact[: d.ncon])

    @staticmethod
    def released_check(world: World, entity: str, label: str) -> Check:
        """``released``: the robot no longer holds ``entity`` (:meth:`is_held`); else "<label> still held"."""
        return "released", not Task.is_held(world, entity), f"{label} still held"

    @staticmethod
    def lift_check(world: World, entity: str, z0: float, minimum: float, label: str, verb: str = "lifted",
                   digits: int = 0) -> tuple[Check, float]:
        """``lifted``: entity ``entity``'s first body has risen at least ``minimum`` above ``z0`` (world z, metres).

        Returns:
            (the check, saying "<label> <verb> 2.1 cm < 3 cm" (``digits`` decimals on the minimum) when it fails;
            the rise, metres).
        """
        lifted = float(Task.pose_of(world, entity)[0][2]) - z0
        return ("lifted", lifted >= minimum,
                f"{label} {verb} {lifted * 100:.1f} cm < {minimum * 100:.{digits}f} cm"), lifted

    @staticmethod
    def lifted_evaluation(world: World, entity: str, z0: float, minimum: float, label: str, verb: str = "lifted",
                          digits: int = 0) -> Evaluation:
        """The judgement of a lifting task: the one :meth:`lift_check` predicate, the rise as ``lifted_m``."""
        check, lifted = Task.lift_check(world, entity, z0, minimum, label, verb, digits)
        return Evaluation.judge([check], lifted_m=lifted)

    @staticmethod
    def settle(world: World, steps: int = 200) -> None:
        """Let the placed objects settle (arm held at its set-point)."""
        mujoco.mj_forward(world.model, world.data)
        world.step(steps)

    @staticmethod
    def sample_positions(
        rng: np.random.Generator, n: int, low: tuple[float, float], high: tuple[float, float], min_distance: float,
        max_tries: int = 1000,
    ) -> np.ndarray:
        """``n`` xy positions uniform in the box [low, high] (metres) with pairwise distance >= min_distance."""
        out: list[np.ndarray] = []
        for _ in range(max_tries):
            p = rng.uniform(low, high)
            if all(np.linalg.norm(p - q) >= min_distance for q in out):
                out.append(p)
                if len(out) == n:
                    return np.array(out)
        raise RuntimeError(f"could not place {n} objects {min_distance} m apart in {low}..{high}")


def footprint_contains(center: np.ndarray, R: np.ndarray, half: tuple[float, float], p: np.ndarray,
                       margin: float = 0.0) -> bool:
    """True when the xy of ``p`` lies in the rotated rectangle (centre, rotation R, half sizes) grown by margin."""
    local = R.T @ (np.asarray(p, dtype=float) - np.asarray(center, dtype=float))
    return bool(abs(local[0]) <= half[0] + margin and abs(local[1]) <= half[1] + margin)
