"""The AgileX Piper arm over ``piper_sdk`` (``C_PiperInterface_V2``, socketcan), every command through the safety
limits of :mod:`hiwe.real.safety`.

:class:`PiperArm` wraps an SDK object: the real interface (:meth:`PiperArm.open`, which needs the CAN port up:
``bash can_activate.sh can0 1000000`` from the piper_sdk package) or any object with the same methods (the tests'
recording fake). The SDK calls used: ``ConnectPort``, ``EnableArm(7, 0x02)`` / ``GetArmEnableStatus``,
``GetArmJointMsgs``, ``GetArmGripperMsgs``, ``ModeCtrl(0x01, 0x01, speed, 0x00)`` (CAN command mode, MOVE J),
``JointCtrl`` (six joints, 0.001 degree), ``GripperCtrl`` (stroke 0.001 mm, effort 0.001 N*m, 0x01 enable),
``EmergencyStop(0x01)`` (stop) / ``EmergencyStop(0x02)`` (resume), ``DisconnectPort``. Units are converted in
:mod:`hiwe.real.units` only.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from hiwe.errors import MissingDependencyError, RobotConnectionError, SafetyError, WatchdogError
from hiwe.real.kinematics import PiperKinematics
from hiwe.real.safety import SafetyGuard, SafetyLimits
from hiwe.real.units import effort_to_sdk, m_to_um, mdeg_to_rad, rad_to_mdeg, um_to_m

#: The SDK's control mode for CAN commands and its MOVE J mode.
CAN_COMMAND_MODE, MOVE_J = 0x01, 0x01
#: ``EnableArm`` motor number for every motor, and its enable flag.
ALL_MOTORS, ENABLE = 7, 0x02
#: ``EmergencyStop`` codes.
STOP, RESUME = 0x01, 0x02


class PiperArm:
    """The arm (see the module docstring).

    Args:
        sdk: a ``C_PiperInterface_V2`` (or an object with its methods).
        limits: the safety envelope every command passes.
        kinematics: the arm's model (the safety checks' forward kinematics).
        clock: monotonic seconds; ``sleep``: waits (fakes in the tests).
    """

    def __init__(self, sdk: Any, limits: SafetyLimits | None = None, kinematics: PiperKinematics | None = None,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep) -> None:
        self.sdk = sdk
        self.kin = kinematics or PiperKinematics()
        self.guard = SafetyGuard(limits, self.kin, clock)
        self.clock, self.sleep = clock, sleep
        self.connected = False
        self.target: np.ndarray | None = None  # the last joint target sent
        #: every command sent, in order: ``{"t": clock s, "q": (6,) rad}`` or ``{"t", "gripper_m"}``
        self.sent: list[dict] = []

    @classmethod
    def open(cls, can: str = "can0", **kw: Any) -> PiperArm:
        """The arm on CAN port ``can`` (the real SDK; the port must be up). Not connected yet: :meth:`connect`.

        Raises:
            MissingDependencyError: piper_sdk is not installed (``pip install -e '.[real]'``).
        """
        try:
            from piper_sdk import C_PiperInterface_V2
        except ImportError as e:  # pragma: no cover - the real extra is installed by make install
            raise MissingDependencyError("the Piper arm needs piper_sdk: pip install -e '.[real]'") from e
        return cls(C_PiperInterface_V2(can), **kw)

    # -- connection ----------------------------------------------------------------------------------------------

    def connect(self, timeout_s: float = 5.0, poll_s: float = 0.05) -> None:
        """Start the SDK's reader, enable every motor and the gripper.

        Raises:
            RobotConnectionError: the motors did not report enabled within ``timeout_s``.
        """
        self.sdk.ConnectPort()
        t0 = self.clock()
        while True:
            self.sdk.EnableArm(ALL_MOTORS, ENABLE)
            status = list(self.sdk.GetArmEnableStatus())
            if len(status) == 6 and all(status):
                break
            if self.clock() - t0 > timeout_s:
                off = [i + 1 for i, s in enumerate(status) if not s]
                raise RobotConnectionError(f"Piper motors {off or 'all'} not enabled after {timeout_s:g} s "
                                           f"(is the arm powered and the CAN port up?)")
            self.sleep(poll_s)
        self.sdk.GripperCtrl(0, 0, 0x01, 0)
        self.connected = True

    def disconnect(self) -> None:
        """Stop the SDK's reader (the motors stay as they are)."""
        self.sdk.DisconnectPort()
        self.connected = False

    # -- state ----------------------------------------------------------------------------------------------------

    def joints(self) -> np.ndarray:
        """(6,) measured joint angles, radians."""
        js = self.sdk.GetArmJointMsgs().joint_state
        return mdeg_to_rad([js.joint_1, js.joint_2, js.joint_3, js.joint_4, js.joint_5, js.joint_6])

    def gripper_width(self) -> float:
        """Measured gripper stroke, metres."""
        return float(um_to_m(self.sdk.GetArmGripperMsgs().gripper_state.grippers_angle)[0])

    def start_joints(self) -> np.ndarray:
        """(6,) radians the next command starts from: the last target sent, else the measured joints."""
        return self.joints() if self.target is None else self.target

    def tcp_pose(self) -> np.ndarray:
        """(4, 4) TCP pose in the base frame from the measured joints (the model's forward kinematics)."""
        return self.kin.fk(self.joints())

    # -- commands -------------------------------------------------------------------------------------------------

    def move_joints(self, q: np.ndarray) -> None:
        """Send one joint target (6,) radians, after the safety checks.

        Raises:
            SafetyError: refused by :class:`~hiwe.real.safety.SafetyGuard` (nothing is sent).
        """
        self._ensure_connected()
        q = self.guard.check_joints(q, self.joints())
        self.sdk.ModeCtrl(CAN_COMMAND_MODE, MOVE_J, int(self.guard.limits.speed_percent), 0x00)
        self.sdk.JointCtrl(*rad_to_mdeg(q))
        self.target = q
        self.sent.append({"t": self.clock(), "q": np.asarray(q, dtype=float).copy()})

    def follow(self, path: np.ndarray, dt: float) -> None:
        """Stream a joint path (N, 6) radians, one target every ``dt`` seconds; every target is checked before the
        first is sent (a path with any refused point sends nothing), and again as it is sent. Before each target
        after the first the watchdog is checked: a stream that stalled for more than ``watchdog_s`` while the arm
        was still moving is stopped there (emergency stop, nothing more sent), not resumed.

        Raises:
            SafetyError: a refused point (with its index).
            WatchdogError: the stream stalled while the arm moved (the stop was sent).
        """
        path = np.atleast_2d(np.asarray(path, dtype=float))
        self.check_path(path)
        for i, q in enumerate(path):
            if i:
                self.check_watchdog()
            self.move_joints(q)
            self.sleep(dt)

    def check_path(self, path: np.ndarray) -> None:
        """Refuse a joint path (N, 6) radians before anything moves: each point within the joint limits, the
        steps between points within the step limits, every TCP inside the box.

        Raises:
            SafetyError: naming the first refused point.
        """
        probe = SafetyGuard(self.guard.limits, self.kin, clock=lambda: 0.0)
        probe.stopped = self.guard.stopped
        start = self.start_joints()
        for i, q in enumerate(np.atleast_2d(np.asarray(path, dtype=float))):
            try:
                probe.check_joints(q, start)
            except SafetyError as e:
                raise SafetyError(f"path point {i + 1} of {len(path)}: {e}") from None
            probe.last_t = None  # speeds are checked as the points are sent; here the geometry only

    def set_gripper(self, width_m: float, effort: float = 1.0) -> None:
        """Command the gripper stroke (metres) with ``effort`` (N*m), after the safety checks.

        Raises:
            SafetyError: refused (nothing is sent).
        """
        self._ensure_connected()
        w, f = self.guard.check_gripper(width_m, effort)
        self.sdk.GripperCtrl(m_to_um(w)[0], effort_to_sdk(f), 0x01, 0)
        self.sent.append({"t": self.clock(), "gripper_m": float(w)})

    def emergency_stop(self) -> None:
        """Send the emergency stop; every command is refused until :meth:`resume`."""
        self.sdk.EmergencyStop(STOP)
        self.guard.stopped = True
        self.target = None

    def resume(self) -> None:
        """Release the emergency stop (the arm holds where it stopped; the next command starts from there)."""
        self.sdk.EmergencyStop(RESUME)
        self.guard.stopped = False
        self.guard.last_q, self.guard.last_t = None, None

    def check_watchdog(self, tol_rad: float = 0.01) -> None:
        """Emergency-stop the arm if it is still moving toward its last target and no command came within the
        watchdog period (call it from the control loop or a monitor thread).

        Raises:
            WatchdogError: the stop was sent.
        """
        if self.target is None or self.guard.stopped:
            return
        moving = float(np.max(np.abs(self.joints() - self.target))) > tol_rad
        if self.guard.watchdog_expired(moving):
            self.emergency_stop()
            raise WatchdogError(f"no command for more than {self.guard.limits.watchdog_s:g} s while the arm was "
                                f"moving: emergency stop sent")

    def _ensure_connected(self) -> None:
        if not self.connected:
            raise RobotConnectionError("the arm is not connected: call connect() first")
