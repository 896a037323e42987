"""HGM on the real cell: the Piper's gripper as HGM's collision boxes, and HGM's grasps on the sensor world's cloud.

The boxes are the twin's gripper (:mod:`hiwe.real.twin_model`), which is the gripper of the kinematic model: in the
gripper frame (x = finger-closing axis, z = approach, origin = the TCP, midway between the pads) the fingers are
12 mm thick, 24 mm wide and reach from 42 mm behind the TCP to 8 mm beyond it; the palm is 80 x 40 mm from the
flange (0.13 m behind the TCP) to the fingers' roots; the wrist (links 5 and 6) a 70 mm square 9 cm behind the
flange. Measure your gripper if it is not AgileX's default one, as for the TCP offset.
"""

from __future__ import annotations

from hiwe.grasping.collision import GripperModel
from hiwe.grasping.hgm import HGM, HGMConfig
from hiwe.real.kinematics import PIPER_GRIPPER_RANGE

#: The Piper's gripper as HGM's box model (see the module docstring), metres.
PIPER_GRIPPER = GripperModel(
    open_width=PIPER_GRIPPER_RANGE[1], finger_half_width=0.012, finger_tip=0.008, finger_tip_thickness=0.012,
    finger_root_z=-0.030, finger_root_thickness=0.012, finger_base_z=-0.042,
    hand_boxes=(((-0.04, -0.02, -0.13), (0.04, 0.02, -0.042)),
                ((-0.035, -0.035, -0.22), (0.035, 0.035, -0.13))),
)
#: A refined grasp's pre-grasp lies this far back along its approach (low, high), metres: the Piper reaches little
#: above its grasps when pointing down (the simulation's Panda: 0.05 .. 0.20).
PIPER_PREGRASP_RANGE = (0.025, 0.10)


def piper_hgm(config: HGMConfig | None = None) -> HGM:
    """HGM with the Piper's gripper: candidates no wider than its stroke, checked with :data:`PIPER_GRIPPER`; by
    default from the ``topdown`` generator (:mod:`hiwe.grasping.topdown`: one camera sees too little of an object's
    far side for antipodal pairs)."""
    from dataclasses import replace

    cfg = config or HGMConfig(generator="topdown")
    cfg = replace(cfg, max_width=min(cfg.max_width, PIPER_GRIPPER_RANGE[1]))
    return HGM(cfg, gripper=replace(PIPER_GRIPPER, margin=cfg.collision_margin))


__all__ = ["PIPER_GRIPPER", "PIPER_PREGRASP_RANGE", "piper_hgm"]
