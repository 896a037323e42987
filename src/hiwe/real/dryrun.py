"""A dry-run stand-in for the Piper SDK: it takes every command :class:`hiwe.real.piper.PiperArm` sends, records
it (with the time, in SI units beside the SDK's integers) and moves a virtual arm there at once, so that a plan can
be run end to end without the arm and the command stream it would send inspected or written to JSONL
(:meth:`DryRunSDK.write`). Nothing opens a CAN port."""

from __future__ import annotations

import json
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from hiwe.real.units import mdeg_to_rad, rad_to_mdeg, um_to_m


class DryRunSDK:
    """The ``C_PiperInterface_V2`` methods the arm uses (see the module docstring).

    Args:
        joints: the virtual arm's start joints (6,) radians.
    """

    def __init__(self, joints: np.ndarray | None = None) -> None:
        self.q_mdeg = rad_to_mdeg(np.zeros(6) if joints is None else joints)
        self.gripper_um = 0
        self.commands: list[dict[str, Any]] = []
        self.t0 = time.monotonic()

    def _log(self, name: str, args: tuple, **si: Any) -> None:
        self.commands.append({"t": round(time.monotonic() - self.t0, 4), "call": name, "args": list(args), **si})

    def ConnectPort(self, *args: Any) -> None:  # noqa: N802 - the SDK's names
        self._log("ConnectPort", args)

    def DisconnectPort(self, *args: Any) -> None:  # noqa: N802
        self._log("DisconnectPort", args)

    def EnableArm(self, *args: Any) -> None:  # noqa: N802
        self._log("EnableArm", args)

    def GetArmEnableStatus(self) -> list[bool]:  # noqa: N802
        return [True] * 6

    def GetArmJointMsgs(self) -> Any:  # noqa: N802
        j = self.q_mdeg
        return SimpleNamespace(joint_state=SimpleNamespace(**{f"joint_{i + 1}": j[i] for i in range(6)}))

    def GetArmGripperMsgs(self) -> Any:  # noqa: N802
        return SimpleNamespace(gripper_state=SimpleNamespace(grippers_angle=self.gripper_um, grippers_effort=0))

    def ModeCtrl(self, *args: Any) -> None:  # noqa: N802
        self._log("ModeCtrl", args)

    def JointCtrl(self, *args: int) -> None:  # noqa: N802
        self.q_mdeg = list(args)
        self._log("JointCtrl", args, joints_rad=[round(float(v), 6) for v in mdeg_to_rad(args)])

    def GripperCtrl(self, *args: int) -> None:  # noqa: N802
        self.gripper_um = int(args[0])
        self._log("GripperCtrl", args, stroke_m=round(float(um_to_m(args[0])[0]), 6))

    def EmergencyStop(self, *args: int) -> None:  # noqa: N802
        self._log("EmergencyStop", args)

    def write(self, path: str | Path) -> Path:
        """The recorded commands as JSON lines."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("".join(json.dumps(c) + "\n" for c in self.commands))
        return p
