"""A recording fake of piper_sdk's ``C_PiperInterface_V2``: the methods :class:`hiwe.real.piper.PiperArm` calls,
each call recorded as ``(name, args)``; joint and gripper commands become the measured state (``lag`` keeps the
arm where it was, to simulate a stalled arm). Nothing opens a CAN port."""

from __future__ import annotations

from types import SimpleNamespace


class FakePiperSDK:
    def __init__(self, joints_mdeg=(0, 0, 0, 0, 0, 0), enable_after: int = 1, lag: bool = False) -> None:
        self.calls: list[tuple[str, tuple]] = []
        self.joints = list(joints_mdeg)
        self.gripper = 0
        self.enable_calls = 0
        self.enable_after = enable_after
        self.lag = lag

    def _rec(self, name: str, *args) -> None:
        self.calls.append((name, args))

    def ConnectPort(self, *args) -> None:  # noqa: N802 - the SDK's names
        self._rec("ConnectPort", *args)

    def DisconnectPort(self, *args) -> None:  # noqa: N802
        self._rec("DisconnectPort", *args)

    def EnableArm(self, motor_num=7, enable_flag=0x02) -> None:  # noqa: N802
        self._rec("EnableArm", motor_num, enable_flag)
        self.enable_calls += 1

    def GetArmEnableStatus(self) -> list[bool]:  # noqa: N802
        return [self.enable_calls >= self.enable_after] * 6

    def GetArmJointMsgs(self):  # noqa: N802
        j = self.joints
        return SimpleNamespace(joint_state=SimpleNamespace(joint_1=j[0], joint_2=j[1], joint_3=j[2], joint_4=j[3],
                                                           joint_5=j[4], joint_6=j[5]))

    def GetArmGripperMsgs(self):  # noqa: N802
        return SimpleNamespace(gripper_state=SimpleNamespace(grippers_angle=self.gripper, grippers_effort=0))

    def ModeCtrl(self, *args) -> None:  # noqa: N802
        self._rec("ModeCtrl", *args)

    def JointCtrl(self, *args) -> None:  # noqa: N802
        self._rec("JointCtrl", *args)
        if not self.lag:
            self.joints = list(args)

    def GripperCtrl(self, *args) -> None:  # noqa: N802
        self._rec("GripperCtrl", *args)
        self.gripper = args[0]

    def EmergencyStop(self, *args) -> None:  # noqa: N802
        self._rec("EmergencyStop", *args)

    def sent(self, name: str) -> list[tuple]:
        return [a for n, a in self.calls if n == name]
