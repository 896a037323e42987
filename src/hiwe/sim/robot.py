"""Robot descriptions: which joints, site and bodies of a MuJoCo model are the arm, its TCP and its fingers.

The motion stack (:mod:`hiwe.motion.ik`, :mod:`hiwe.motion.collision`, :mod:`hiwe.motion.planner`,
:mod:`hiwe.motion.plan_executor`) finds the robot in a model through a :class:`RobotSpec`, so the same code drives
HiWE's own world (:data:`PANDA`) and robosuite's (:mod:`hiwe.suites.robosuite_env`), whose Panda carries other
names, a grip site 3.6 mm beyond the fingertip pads' centre, and a base that does not sit at the model's origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RobotSpec:
    """Names and placement of a 7-joint arm with a parallel gripper in a MuJoCo model.

    Attributes:
        arm_joints: the 7 arm hinge joints, base to wrist (their order is the order of every joint vector).
        finger_joints: the two finger slide joints (left, right).
        tcp_site: a site rigidly on the hand whose frame has x = finger-closing axis, z = approach axis.
        tcp_offset: the TCP (midway between the fingertip pads) lies this far along ``tcp_site``'s z axis from the
            site's origin, metres (0 when the site is the TCP).
        left_finger, right_finger: bodies on each side of the gripper (a held object touches both sides).
        hand_body: the body the fingers are mounted on (held objects move rigidly with it).
        origin: position, in the model's world frame, of HiWE's world frame (robot base frame, table top z = 0;
            axes parallel to the model's): every pose the motion stack takes or returns is relative to it, metres.
    """

    arm_joints: tuple[str, ...]
    finger_joints: tuple[str, str]
    tcp_site: str
    left_finger: tuple[str, ...]
    right_finger: tuple[str, ...]
    hand_body: str
    tcp_offset: float = 0.0
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if len(self.arm_joints) != 7:
            raise ValueError(f"RobotSpec: the motion stack drives 7 arm joints, got {len(self.arm_joints)}")
        if len(self.finger_joints) != 2:
            raise ValueError(f"RobotSpec: a parallel gripper has 2 finger joints, got {len(self.finger_joints)}")
        if len(self.origin) != 3 or not np.all(np.isfinite(self.origin)):
            raise ValueError(f"RobotSpec: origin must be 3 finite numbers, got {self.origin}")

    @property
    def origin_array(self) -> np.ndarray:
        """(3,) :attr:`origin` as a float array (a copy)."""
        return np.asarray(self.origin, dtype=float)


#: Distance from the Panda hand body's origin to the fingertip pads' centre along its z axis, metres (robosuite's
#: gripper model: pads' centre at z = 0.0524 + 0.056 - 0.015); HiWE's world puts its ``tcp`` site there.
PANDA_PAD_CENTRE_Z = 0.0934

#: robosuite's Franka Panda as composed in HiWE's own world (:mod:`hiwe.sim.world`, under the ``panda/`` prefix).
PANDA = RobotSpec(
    arm_joints=tuple(f"panda/joint{i}" for i in range(1, 8)),
    finger_joints=("panda/gripper/finger_joint1", "panda/gripper/finger_joint2"),
    tcp_site="panda/gripper/tcp",
    left_finger=("panda/gripper/leftfinger", "panda/gripper/finger_joint1_tip"),
    right_finger=("panda/gripper/rightfinger", "panda/gripper/finger_joint2_tip"),
    hand_body="panda/gripper/right_gripper",
)
