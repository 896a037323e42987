"""Where robosuite's Franka Panda assets live (found without importing robosuite, which is slow and chatty)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from hiwe.errors import MissingDependencyError


def robosuite_assets() -> Path:
    """Path of ``robosuite/models/assets``; MissingDependencyError with the install command when absent."""
    spec = importlib.util.find_spec("robosuite")
    if spec is None or not spec.submodule_search_locations:
        raise MissingDependencyError(
            "robosuite provides the Franka Panda model: pip install 'robosuite==1.5.2' (or make install)"
        )
    path = Path(next(iter(spec.submodule_search_locations))) / "models" / "assets"
    if not (path / "robots" / "panda" / "robot.xml").is_file():
        raise MissingDependencyError(
            f"robosuite at {path.parent.parent} has no Panda assets; reinstall robosuite==1.5.2"
        )
    return path


def panda_robot_xml() -> Path:
    """The Panda arm MJCF shipped with robosuite."""
    return robosuite_assets() / "robots" / "panda" / "robot.xml"


def panda_gripper_xml() -> Path:
    """The Panda parallel gripper MJCF shipped with robosuite."""
    return robosuite_assets() / "grippers" / "panda_gripper.xml"
