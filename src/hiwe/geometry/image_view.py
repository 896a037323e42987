"""The input of planners that read the pointed image: a lifted scene plus the image view it was pointed in.

Only planners that declare it (``Planner.reads_image``) receive an :class:`~hiwe.types.ImageScene`; the others get
the plain :class:`~hiwe.types.SceneDescription` (3D data only).
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np

from hiwe.types import CameraFrame, ImageScene, ImageView, ObjectPoints2D, SceneDescription


def image_view(frame: CameraFrame, pointed: ObjectPoints2D) -> ImageView:
    """The :class:`~hiwe.types.ImageView` of a pointer's answer on ``frame`` (arrays shared, read-only).

    ``points`` are the answer's (N, 2) float64 pixel coordinates (u, v) per object, in the pointer's order.
    """
    return ImageView(camera=frame.name, K=frame.K, T_world_camera=frame.T_world_camera, depth=frame.depth,
                     points={k: np.asarray(v, dtype=float).reshape(-1, 2) for k, v in pointed.points.items()})


def with_view(scene: SceneDescription, view: ImageView) -> ImageScene:
    """``scene`` (its fields unchanged, arrays shared) together with ``view``."""
    return ImageScene(**{f.name: getattr(scene, f.name) for f in fields(SceneDescription)}, view=view)


def image_scene(scene: SceneDescription, frame: CameraFrame, pointed: ObjectPoints2D) -> ImageScene:
    """``scene`` with the view of ``pointed`` (the answer on ``frame``, the camera it was pointed on)."""
    return with_view(scene, image_view(frame, pointed))


def view_of(scene: SceneDescription) -> ImageView | None:
    """The image view ``scene`` carries when it is an :class:`~hiwe.types.ImageScene`, else None."""
    return scene.view if isinstance(scene, ImageScene) else None


__all__ = ["image_scene", "image_view", "view_of", "with_view"]
