"""The paper's four real-cell tasks re-created in the twin: move_spray_bottle, open_drawer, open_jar, sort_object.

Each builder draws one episode's scene from a seed (object poses vary across episodes, as in the paper's trials)
and returns its MJCF bodies, the instruction, the task-relevant objects (what a PRIVILEGED oracle pointer points
at) and its success check. The checks read the twin's simulator state: they are the task's judge, never a stage.
Sizes are those of small real objects that the Piper's top-down reach (its TCP points straight down only below
z ~0.11 m at 0.30 m from the base; :mod:`hiwe.real.kinematics`) can grasp. World frame = the arm's base frame,
table top z = 0, metres.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hiwe.errors import ConfigError
from hiwe.real.twin_model import SCENE_CONTACT

#: Drawer parts collide with the arm only (bit 4; the arm's bit 2): they slide inside the cabinet's shell.
DRAWER_CONTACT = 'contype="4" conaffinity="2"'


@dataclass(frozen=True)
class TwinTask:
    """One episode's scene of a real-cell task in the twin.

    Attributes:
        name: the task.
        instruction: what the pointer and the planner are told.
        relevant: the task-relevant entities (a PRIVILEGED oracle pointer's objects).
        bodies: MJCF bodies under the world body; each entity's top body is named ``entities``' key.
        entities: MuJoCo body name -> entity name (the pointer's object names).
        check: ``check(twin) -> (success, reason)`` on the twin's state (the task's judge).
    """

    name: str
    instruction: str
    relevant: tuple[str, ...]
    bodies: str
    entities: dict[str, str] = field(default_factory=dict)
    check: Callable = lambda twin: (False, "no check")


def _yaw_quat(yaw: float) -> str:
    return f"{np.cos(yaw / 2):.6f} 0 0 {np.sin(yaw / 2):.6f}"


def _up(twin, body: str) -> float:
    """cos of the angle between a body's z axis and the world's."""
    return float(twin.data.xmat[twin.model.body(body).id].reshape(3, 3)[2, 2])


def move_spray_bottle(rng: np.random.Generator) -> TwinTask:
    """Pick the spray bottle (0.044 m across, 0.085 m tall) and stand it on the plate (0.11 m across)."""
    side = rng.choice([-1.0, 1.0])
    b = np.array([rng.uniform(0.21, 0.28), side * rng.uniform(0.06, 0.13)])
    p = np.array([rng.uniform(0.21, 0.28), -side * rng.uniform(0.06, 0.13)])
    bodies = f"""
<body name="spray_bottle" pos="{b[0]:.4f} {b[1]:.4f} 0" quat="{_yaw_quat(rng.uniform(-np.pi, np.pi))}">
  <freejoint/>
  <geom type="cylinder" size="0.022 0.035" pos="0 0 0.035" mass="0.15" rgba="0.85 0.9 0.95 1" {SCENE_CONTACT}/>
  <geom type="box" size="0.012 0.01 0.0075" pos="0 0 0.0775" mass="0.01" rgba="0.1 0.35 0.8 1" {SCENE_CONTACT}/>
  <geom type="box" size="0.01 0.004 0.004" pos="0.016 0 0.08" mass="0.002" rgba="0.1 0.35 0.8 1" {SCENE_CONTACT}/>
</body>
<body name="plate" pos="{p[0]:.4f} {p[1]:.4f} 0">
  <geom type="cylinder" size="0.055 0.002" pos="0 0 0.002" rgba="0.2 0.7 0.3 1" {SCENE_CONTACT}/>
</body>"""

    def check(twin) -> tuple[bool, str]:
        xy = twin.body_pos("spray_bottle")
        off = float(np.linalg.norm(xy[:2] - twin.body_pos("plate")[:2]))
        if _up(twin, "spray_bottle") < 0.9:
            return False, "the bottle fell over"
        if off > 0.045 or xy[2] > 0.02:
            return False, f"the bottle is {off * 100:.1f} cm from the plate's centre (at most 4.5 cm)"
        return True, "the bottle stands on the plate"

    return TwinTask("move_spray_bottle", "move the spray bottle onto the plate", ("spray bottle", "plate"), bodies,
                    {"spray_bottle": "spray bottle", "plate": "plate"}, check)


def open_drawer(rng: np.random.Generator) -> TwinTask:
    """Pull the drawer out of its cabinet (0.16 x 0.20 x 0.10 m, turned up to 20 degrees) by at least 6 cm."""
    c = np.array([rng.uniform(0.38, 0.42), rng.uniform(-0.08, 0.08)])
    yaw = rng.uniform(-np.radians(20), np.radians(20))
    wood, front, metal = "0.75 0.7 0.6 1", "0.6 0.45 0.3 1", "0.2 0.2 0.22 1"
    shell = [("0 0 0.095", "0.08 0.1 0.005"), ("0.075 0 0.05", "0.005 0.1 0.05"),
             ("0 0.095 0.05", "0.08 0.005 0.05"), ("0 -0.095 0.05", "0.08 0.005 0.05")]
    walls = "\n".join(f'  <geom type="box" pos="{p}" size="{s}" rgba="{wood}" {SCENE_CONTACT}/>' for p, s in shell)
    bodies = f"""
<body name="cabinet" pos="{c[0]:.4f} {c[1]:.4f} 0" quat="{_yaw_quat(yaw)}">
{walls}
  <body name="drawer_box" pos="-0.08 0 0">
    <joint name="drawer_slide" type="slide" axis="-1 0 0" range="0 0.13" damping="5"/>
    <geom type="box" pos="-0.004 0 0.045" size="0.004 0.088 0.043" mass="0.1" rgba="{front}" {DRAWER_CONTACT}/>
    <geom type="box" pos="0.07 0 0.006" size="0.07 0.085 0.004" mass="0.1" rgba="{wood}" {DRAWER_CONTACT}/>
    <body name="drawer_handle" pos="-0.055 0 0.05">
      <geom type="box" size="0.005 0.045 0.006" mass="0.01" rgba="{metal}" {DRAWER_CONTACT}/>
      <geom type="box" pos="0.026 0.04 0" size="0.025 0.004 0.004" mass="0.005" rgba="{metal}" {DRAWER_CONTACT}/>
      <geom type="box" pos="0.026 -0.04 0" size="0.025 0.004 0.004" mass="0.005" rgba="{metal}" {DRAWER_CONTACT}/>
    </body>
  </body>
</body>"""

    def check(twin) -> tuple[bool, str]:
        opened = float(twin.data.qpos[twin.model.joint("drawer_slide").qposadr[0]])
        if opened < 0.06:
            return False, f"the drawer is open {opened * 100:.1f} cm (at least 6 cm)"
        return True, f"the drawer is open {opened * 100:.1f} cm"

    return TwinTask("open_drawer", "open the drawer", ("drawer", "drawer handle"), bodies,
                    {"cabinet": "drawer", "drawer_handle": "drawer handle"}, check)


def open_jar(rng: np.random.Generator) -> TwinTask:
    """Take the lid (0.054 m across) off the jar (0.05 m across, 0.035 m tall, fixed to the table)."""
    j = np.array([rng.uniform(0.21, 0.27), rng.uniform(-0.12, 0.12)])
    bodies = f"""
<body name="jar" pos="{j[0]:.4f} {j[1]:.4f} 0">
  <geom type="cylinder" size="0.025 0.0175" pos="0 0 0.0175" rgba="0.75 0.85 0.9 1" {SCENE_CONTACT}/>
</body>
<body name="jar_lid" pos="{j[0]:.4f} {j[1]:.4f} 0.035">
  <freejoint/>
  <geom type="cylinder" size="0.027 0.0075" pos="0 0 0.0075" mass="0.03" rgba="0.85 0.2 0.15 1" {SCENE_CONTACT}/>
</body>"""

    def check(twin) -> tuple[bool, str]:
        lid, jar = twin.body_pos("jar_lid"), twin.body_pos("jar")
        off = float(np.linalg.norm(lid[:2] - jar[:2]))
        if lid[2] - 0.035 >= 0.03 or off > 0.04:
            return True, f"the lid is off the jar ({(lid[2] - 0.035) * 100:.1f} cm up, {off * 100:.1f} cm aside)"
        return False, f"the lid is still on the jar ({(lid[2] - 0.035) * 100:.1f} cm up, {off * 100:.1f} cm aside)"

    return TwinTask("open_jar", "open the jar", ("jar", "jar lid"), bodies, {"jar": "jar", "jar_lid": "jar lid"},
                    check)


def sort_object(rng: np.random.Generator) -> TwinTask:
    """Put the red and the blue block (4 cm cubes) into the bin of their colour (0.11 m square, 3 cm walls)."""
    colours = {"red": "0.85 0.15 0.1 1", "blue": "0.1 0.3 0.85 1"}
    sides = rng.permutation([-1.0, 1.0])
    parts = []
    for (name, rgba), s in zip(colours.items(), sides):
        x, y = rng.uniform(0.30, 0.32), s * rng.uniform(0.10, 0.12)
        walls = [("0 0 0.003", "0.055 0.055 0.003"), ("0.052 0 0.015", "0.003 0.055 0.015"),
                 ("-0.052 0 0.015", "0.003 0.055 0.015"), ("0 0.052 0.015", "0.055 0.003 0.015"),
                 ("0 -0.052 0.015", "0.055 0.003 0.015")]
        geoms = "\n".join(f'  <geom type="box" pos="{p}" size="{sz}" rgba="{rgba}" {SCENE_CONTACT}/>'
                          for p, sz in walls)
        parts.append(f'<body name="{name}_bin" pos="{x:.4f} {y:.4f} 0">\n{geoms}\n</body>')
    ys = rng.permutation([rng.uniform(-0.10, -0.04), rng.uniform(0.04, 0.10)])
    for (name, rgba), y in zip(colours.items(), ys):
        parts.append(f'<body name="{name}_block" pos="{rng.uniform(0.17, 0.20):.4f} {y:.4f} 0.02" '
                     f'quat="{_yaw_quat(rng.uniform(-0.5, 0.5))}">\n  <freejoint/>\n'
                     f'  <geom type="box" size="0.02 0.02 0.02" mass="0.05" rgba="{rgba}" {SCENE_CONTACT}/>\n</body>')

    def check(twin) -> tuple[bool, str]:
        wrong = []
        for name in colours:
            d = twin.body_pos(f"{name}_block") - twin.body_pos(f"{name}_bin")
            if np.max(np.abs(d[:2])) > 0.05 or d[2] > 0.045:
                wrong.append(f"the {name} block is not in the {name} bin")
        return (not wrong), "; ".join(wrong) or "both blocks are in the bins of their colour"

    entities = {f"{n}_{k}": f"{n} {k}" for n in colours for k in ("block", "bin")}
    return TwinTask("sort_object", "sort the blocks into the bins of their colour",
                    ("red block", "blue block", "red bin", "blue bin"), "\n".join(parts), entities, check)


#: The paper's four real tasks, by name.
TWIN_TASKS: dict[str, Callable[[np.random.Generator], TwinTask]] = {
    "move_spray_bottle": move_spray_bottle, "open_drawer": open_drawer, "open_jar": open_jar,
    "sort_object": sort_object,
}


def twin_task(name: str, seed: int) -> TwinTask:
    """Episode ``seed`` of the real-cell task ``name``.

    Raises:
        ConfigError: an unknown task.
    """
    if name not in TWIN_TASKS:
        raise ConfigError(f"unknown real-cell task {name!r}; known: {', '.join(TWIN_TASKS)}")
    return TWIN_TASKS[name](np.random.default_rng(seed))


__all__ = ["TWIN_TASKS", "TwinTask", "twin_task"]
