"""Lamp_on (RLBench ``lamp_on``, Manipulate-Anything's raised button): press the button to light the lamp."""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from hiwe.outcome import Evaluation
from hiwe.planning.protocol import move_line
from hiwe.sim.world import World, WorldBuilder
from hiwe.tasks.articulated import geom_corners, in_front_view, joint_q, robot_clearance, set_joint_q
from hiwe.tasks.base import Task
from hiwe.types import Plan

#: Button housing half sizes (our choice: a 6 x 6 x 3 cm block), metres.
HOUSING_HALF = (0.03, 0.03, 0.015)
#: Button plate radius (RLBench: 3.3 cm across) and half thickness (ours: 8 mm plate), metres.
PLATE_R, PLATE_HALF = 0.0165, 0.004
#: Stroke: the plate stands 27 mm above the housing at rest (MA: raised 2 cm) and travels 27 mm; metres.
STROKE = 0.027
#: Press depth that lights the lamp (MA: 25 mm of the 27 mm stroke), metres.
PRESS = 0.025
#: Spring stiffness (RLBench: 250 N/m) and preload compression (ours: 4 mm, 1 N holding the plate up), N/m, m.
STIFFNESS, PRELOAD = 250.0, 0.004
BUTTON_JOINT = "obj/button/slide"
BULB_OFF = (0.45, 0.45, 0.40, 1.0)
BULB_ON = (1.0, 0.93, 0.45, 1.0)


class LampOn(Task):
    """Turn the lamp on by pressing its button.

    **Task Description**
        A static desk lamp (base, pole, shade, bulb) and, 23 cm from it, a button: a 3.3 cm plate on a
        spring-loaded prismatic joint (250 N/m) standing on a 6 x 6 x 3 cm housing. As in Manipulate-Anything the
        plate is raised (27 mm above the housing: that is its stroke); pressing it 25 mm down turns the lamp's
        bulb from grey to yellow, and it stays on (a step hook latches it, as RLBench's task does when its
        condition is met). The housing size, plate thickness, spring preload and lamp shape are our choices.

    **Randomizations**
        The task root (RLBench: sampled on the workspace plane) in x 0.25..0.42 m, y -0.15..0.15 m of the robot
        base frame, yaw U(-180, 180) deg; lamp at (0.058, -0.073) and button at (0.054, 0.156) in the root frame,
        as in RLBench. A draw is redrawn (our ranges and rules) when it puts the button outside x 0.30..0.48 m (the
        Panda's comfortable top-down reach), the lamp nearer the robot's base than the button (the forearm would
        reach over the lamp), the button, the lamp's base or its shade outside the front image, or the lamp or the
        button within 3 cm of the robot. The instruction variant is drawn by the seed.

    **Success Conditions**
        The light is on: at some moment during the episode the button was pressed at least 25 mm (of 27 mm).
    """

    name: ClassVar[str] = "lamp_on"
    instructions: ClassVar[tuple[str, ...]] = (
        "turn on the light",
        "press the button to turn on the lamp",
        "press the light switch",
        "turn the lamp on",
        "close the gripper and press on the button until the light turns on",
    )
    relevant_objects: ClassVar[tuple[str, ...]] = ("button",)
    LAMP_LOCAL: ClassVar[tuple[float, float]] = (0.058, -0.073)
    BUTTON_LOCAL: ClassVar[tuple[float, float]] = (0.054, 0.156)

    def __init__(self) -> None:
        self.light_on = False
        self.max_press = 0.0

    def build(self, builder: WorldBuilder) -> None:
        metal = [0.25, 0.25, 0.28, 1.0]
        lamp = builder.add_body("lamp", pos=[0.4, -0.1, 0.0], mocap=True)
        cyl = mujoco.mjtGeom.mjGEOM_CYLINDER
        lamp.add_geom(name="obj/lamp/base", type=cyl, size=[0.06, 0.01, 0], pos=[0, 0, 0.01], rgba=metal)
        lamp.add_geom(name="obj/lamp/pole", type=cyl, size=[0.008, 0.125, 0], pos=[0, 0, 0.145], rgba=metal)
        lamp.add_geom(name="obj/lamp/shade", type=cyl, size=[0.055, 0.03, 0], pos=[0, 0, 0.33],
                      rgba=[0.15, 0.35, 0.3, 1.0])
        lamp.add_geom(name="obj/lamp/bulb", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.035, 0, 0],
                      pos=[0, 0, 0.285], rgba=list(BULB_OFF))
        housing = builder.add_body("button base", pos=[0.4, 0.1, 0.0], mocap=True)
        housing.add_geom(name="obj/button base/geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(HOUSING_HALF),
                         pos=[0, 0, HOUSING_HALF[2]], rgba=[0.2, 0.2, 0.22, 1.0])
        top = 2 * HOUSING_HALF[2]
        plate = builder.add_body("button", parent=housing, pos=[0, 0, top])
        plate.add_joint(name=BUTTON_JOINT, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1], range=[-STROKE, 0.0],
                        limited=mujoco.mjtLimited.mjLIMITED_TRUE, stiffness=STIFFNESS, springref=PRELOAD,
                        damping=3.0, armature=0.2,  # armature: the mechanism's reflected inertia (stiffer contacts)
                        solref_limit=[0.004, 1.0], solimp_limit=[0.99, 0.999, 0.001, 0.5, 2.0])  # a hard stop
        plate.add_geom(name="obj/button/plate", type=cyl, size=[PLATE_R, PLATE_HALF, 0],
                       pos=[0, 0, STROKE + PLATE_HALF], rgba=[0.85, 0.12, 0.1, 1.0], mass=0.01)
        plate.add_geom(name="obj/button/stem", type=cyl, size=[0.006, STROKE / 2, 0], pos=[0, 0, STROKE / 2],
                       rgba=[0.6, 0.6, 0.6, 1.0], contype=0, conaffinity=0, mass=0.001)
        builder.spec.add_exclude(bodyname1=housing.name, bodyname2=plate.name)

    # --- mechanism --------------------------------------------------------------------------------------
    @staticmethod
    def press_depth(world: World) -> float:
        """How far the button is pressed down, metres (0 at rest, 0.027 at the stop)."""
        return -joint_q(world, BUTTON_JOINT)

    def _switch(self, world: World) -> None:
        """Step hook: light the bulb (and keep it lit) once the button is pressed 25 mm."""
        depth = self.press_depth(world)
        if depth > self.max_press:
            self.max_press = depth
        if not self.light_on and depth >= PRESS:
            world.model.geom_rgba[world.model.geom("obj/lamp/bulb").id] = BULB_ON
            self.light_on = True

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        m = world.model
        m.geom_rgba[m.geom("obj/lamp/bulb").id] = BULB_OFF
        for _ in range(1000):
            root = np.array([rng.uniform(0.25, 0.42), rng.uniform(-0.15, 0.15), 0.0])
            yaw = rng.uniform(-np.pi, np.pi)
            c, s = np.cos(yaw), np.sin(yaw)
            R2 = np.array([[c, -s], [s, c]])
            lamp = root + np.r_[R2 @ np.array(self.LAMP_LOCAL), 0.0]
            button = root + np.r_[R2 @ np.array(self.BUTTON_LOCAL), 0.0]
            self.place(world, "lamp", lamp, yaw)
            self.place(world, "button base", button, yaw)
            set_joint_q(world, BUTTON_JOINT, 0.0)
            if not 0.30 <= button[0] <= 0.48 or np.linalg.norm(lamp[:2]) < np.linalg.norm(button[:2]):
                continue
            if robot_clearance(world, ("lamp", "button base", "button")) < 0.03:
                continue
            pts = np.concatenate([geom_corners(world, g) for g in ("obj/button base/geom", "obj/lamp/base",
                                                                   "obj/lamp/shade")])
            if in_front_view(world, pts):
                break
        self.light_on = False
        self.max_press = 0.0
        world.step_hooks.append(self._switch)
        self.settle(world)

    def evaluate(self, world: World) -> Evaluation:
        why = f"button pressed {self.max_press * 1000:.1f} mm at most < {PRESS * 1000:.0f} mm: the light is off"
        return Evaluation.judge([("light_on", self.light_on, why)], light_on=self.light_on,
                                max_press_m=self.max_press, press_m=self.press_depth(world))

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: closed gripper (a fist) above the true button, fingers side by side across the direction
        from the robot's base; press straight down to 1.5 mm past the stop (28.5 mm); back up."""
        m, d = world.model, world.data
        g = m.geom("obj/button/plate").id
        top = d.geom_xpos[g] + np.array([0.0, 0.0, PLATE_HALF])
        closing = np.array([-top[1], top[0], 0.0])  # fingers side by side across the reach direction
        tip = 0.0128  # fingertips' reach beyond the TCP along the approach, m
        press = top + np.array([0.0, 0.0, tip - (STROKE + 0.0015)])
        return self.plan_from_lines([
            "close",
            move_line(top + np.array([0.0, 0.0, tip + 0.06]), approach=np.array([0.0, 0.0, -1.0]), closing=closing,
                      note="fist above the button"),
            move_line(press, linear=True, note="press it down"),
            move_line(top + np.array([0.0, 0.0, tip + 0.06]), linear=True, note="release"),
        ])
