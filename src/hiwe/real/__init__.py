"""The real cell: an AgileX Piper arm (``piper_sdk`` over socketcan) and its safety limits.

- :mod:`hiwe.real.units`: every conversion between SI units and the SDK's integers (0.001 degree, 0.001 mm);
- :mod:`hiwe.real.kinematics`: the Piper's kinematic model from its published modified Denavit-Hartenberg
  parameters and joint limits (forward kinematics, damped-least-squares IK);
- :mod:`hiwe.real.safety`: the workspace box, joint, step and speed limits and the command-rate watchdog that every
  command passes, below any planner;
- :mod:`hiwe.real.piper`: the arm interface over an SDK object (``C_PiperInterface_V2``, or the recording fake of
  the tests): connect, enable, state, guarded joint and gripper commands, emergency stop.

No test moves or opens a device: the tests drive :class:`hiwe.real.piper.PiperArm` with a recording fake of the SDK.
"""
