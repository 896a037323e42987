"""The capture loop of the eye-to-hand calibration (``hiwe real calibrate``): move the arm through a list of joint
poses, at each one read the arm's pose and a camera frame, find the board, then solve and write the cell file
(:mod:`hiwe.real.calibration`).

Every motion goes through the arm's safety guard (:meth:`hiwe.real.piper.PiperArm.follow`); poses whose view shows
too few ChArUco corners are skipped and counted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hiwe.errors import CalibrationError
from hiwe.real.calibration import CharucoSpec, HandEyeResult, board_view, solve_eye_to_hand, write_cell
from hiwe.real.execute import joint_path
from hiwe.real.piper import PiperArm


def capture_and_solve(arm: PiperArm, camera: Any, poses: list[np.ndarray], *, spec: CharucoSpec | None = None,
                      step_rad: float = 0.04, settle_s: float = 0.5, cell: str | Path | None = None,
                      log=print) -> tuple[HandEyeResult, dict]:
    """Visit ``poses`` (joint vectors, radians), capture a view at each, solve; write ``cell`` when given.

    Returns:
        (the solution, a report: poses, views used, skipped pose indices).

    Raises:
        CalibrationError: fewer than 3 usable views.
        SafetyError: a pose or the path to it is refused (nothing of that path is sent).
    """
    spec = spec or CharucoSpec()
    dt = step_rad / (0.5 * arm.guard.limits.max_joint_speed_rad_s)
    grippers, views, skipped, K, name = [], [], [], None, ""
    for i, q in enumerate(poses):
        arm.follow(joint_path(arm.start_joints(), q, step_rad), dt)
        arm.sleep(settle_s)
        frame = camera.read()
        K, name = frame.K, frame.name
        view = board_view(frame.rgb, frame.K, spec)
        if view is None:
            skipped.append(i)
            log(f"pose {i + 1}/{len(poses)}: board not found, skipped")
            continue
        grippers.append(arm.tcp_pose())
        views.append(view)
        log(f"pose {i + 1}/{len(poses)}: {len(view.image_points)} corners")
    if len(views) < 3:
        raise CalibrationError(f"only {len(views)} of {len(poses)} poses showed the board (>= 3 needed)")
    result = solve_eye_to_hand(grippers, views, K)
    if cell is not None:
        lim = arm.guard.limits
        write_cell(cell, result, camera=name, K=K, box_low=lim.box_low, box_high=lim.box_high, spec=spec)
    return result, {"poses": len(poses), "views": len(views), "skipped": skipped,
                    "residual_mm": result.residual_mm, "residual_deg": result.residual_deg}
