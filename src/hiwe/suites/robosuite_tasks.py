"""The robosuite tasks HiWE runs, as HiWE sees them: instructions, named entities, relevant objects.

Each :class:`RobosuiteTask` says which robosuite environment to make and how its bodies are named as HiWE
*entities* (the names that segmentation, the oracle pointer, the scene description and the rules planner share).
Success is never judged here: :meth:`hiwe.suites.robosuite_env.RobosuiteEnv.evaluate` reads only the
environment's own ``_check_success()``.

**Tasks** (robosuite 1.5.2, Panda, default options except those in ``env_kwargs``):

- ``Lift``: lift the red cube (robosuite: cube height > table + 0.04 m).
- ``Stack``: stack the red cube (cubeA) on the green one (cubeB) (robosuite: cubeA lifted, touching cubeB, not
  grasped).
- ``PickPlaceCan``: move the can from the right bin into the left bin's corner marked by the can's outline
  (robosuite: the can's centre inside that quadrant of the left bin, less than 0.1 m above its floor, and the
  gripper at least ~4 cm away).
- ``NutAssemblySquare``: put the square nut onto the square peg (robosuite: the nut's centre within 3 cm of the
  peg's axis in x and y, and below table + 0.05 m).
- ``Door``: open the door (robosuite: hinge angle > 0.3 rad). robosuite's default door has a latch: the handle
  must be turned before the door swings.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class RobosuiteTask:
    """A robosuite environment as a HiWE task.

    Attributes:
        name: the robosuite environment name (``Lift``), also HiWE's task name in the ``robosuite`` suite.
        instructions: instruction variants (one is drawn per episode from the episode seed).
        relevant_objects: entities an ideal pointer points at (read by the PRIVILEGED oracle pointer only).
        entities: entity name -> robosuite body names; each body's subtree belongs to the entity.
        support: ``"table"`` (the table top is HiWE's z = 0) or a body whose top face is (``bin1``: the floor of
            the bin the object starts in).
        cameras: HiWE camera names observed (:data:`hiwe.suites.robosuite_world.CAMERAS`); the first is pointed on
            unless the agent says otherwise (its default, ``front``, is robosuite's ``agentview``).
        env_kwargs: extra ``robosuite.make`` options.
    """

    name: str
    instructions: tuple[str, ...]
    relevant_objects: tuple[str, ...]
    entities: dict[str, tuple[str, ...]]
    support: str = "table"
    cameras: tuple[str, ...] = ("front", "side", "wrist")
    env_kwargs: dict = field(default_factory=dict)

    def sample_instruction(self, rng: np.random.Generator) -> str:
        """One instruction variant drawn from ``rng``."""
        return self.instructions[int(rng.integers(len(self.instructions)))]


ROBOSUITE_TASKS: dict[str, RobosuiteTask] = {
    t.name: t
    for t in (
        RobosuiteTask(
            name="Lift",
            instructions=("pick up the red cube and lift it", "lift the red cube", "grasp the red cube and lift it up"),
            relevant_objects=("red cube",),
            entities={"red cube": ("cube_main",)},
        ),
        RobosuiteTask(
            name="Stack",
            instructions=("stack the red cube on the green cube", "put the red cube on top of the green cube",
                          "place the red cube onto the green cube"),
            relevant_objects=("red cube", "green cube"),
            entities={"red cube": ("cubeA_main",), "green cube": ("cubeB_main",)},
        ),
        RobosuiteTask(
            name="PickPlaceCan",
            instructions=("put the can into the bin, on the can marker", "place the can in the bin on the can marker",
                          "move the can into the other bin, onto the can marker"),
            relevant_objects=("can", "can marker"),
            entities={"can": ("Can_main",), "can marker": ("VisualCan_main",), "right bin": ("bin1",),
                      "left bin": ("bin2",), "milk marker": ("VisualMilk_main",),
                      "bread marker": ("VisualBread_main",), "cereal marker": ("VisualCereal_main",)},
            support="bin1",
            cameras=("front", "bird", "wrist"),  # robosuite's bins arena has no sideview
        ),
        RobosuiteTask(
            name="NutAssemblySquare",
            instructions=("put the square nut onto the square peg", "place the square nut on the square peg",
                          "fit the square nut onto the square peg"),
            relevant_objects=("square nut", "square peg"),
            entities={"square nut": ("SquareNut_main",), "square peg": ("peg1",), "round peg": ("peg2",)},
        ),
        RobosuiteTask(
            name="Door",
            instructions=("open the door", "pull the door open", "open the door by its handle"),
            relevant_objects=("door handle",),
            entities={"door handle": ("Door_latch",), "door": ("Door_main",)},
        ),
    )
}
