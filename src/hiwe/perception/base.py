"""The Pointer contract: an image and an instruction in, named image points out."""

from __future__ import annotations

from typing import Protocol

from hiwe.types import CameraFrame, ObjectPoints2D


class Pointer(Protocol):
    """Points at every task-relevant object.

    ``point`` returns pixel coordinates in ``frame``'s image, produced by writing and re-parsing the HiWE
    object-points text (:mod:`hiwe.perception.parse`), so every pointer is a drop-in for every other.
    """

    name: str

    def point(self, frame: CameraFrame, instruction: str) -> ObjectPoints2D:
        """Named points on ``frame`` for ``instruction``; raises PointingError/PointParseError on failure."""
        ...
