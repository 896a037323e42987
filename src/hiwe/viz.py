"""Pictures and videos of episodes: predicted points drawn on the image; mp4 of a rollout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from hiwe.types import CameraFrame, ObjectPoints2D

_PALETTE = [(255, 230, 0), (0, 220, 255), (255, 80, 255), (120, 255, 80), (255, 140, 0), (255, 255, 255)]


def draw_points(frame: CameraFrame, pointed: ObjectPoints2D, scale: int = 3) -> Image.Image:
    """The frame's RGB, upscaled ``scale`` times, with each object's points as labelled rings."""
    h, w = frame.rgb.shape[:2]
    img = Image.fromarray(np.asarray(frame.rgb)).resize((w * scale, h * scale), Image.NEAREST)
    draw = ImageDraw.Draw(img)
    for i, (name, pts) in enumerate(pointed.points.items()):
        color = _PALETTE[i % len(_PALETTE)]
        for u, v in np.asarray(pts):
            x, y = (u + 0.5) * scale, (v + 0.5) * scale
            r = 2 * scale
            draw.ellipse([x - r, y - r, x + r, y + r], outline=color, width=2)
        u0, v0 = np.asarray(pts)[0]
        draw.text(((u0 + 0.5) * scale + 8, (v0 + 0.5) * scale - 14), name, fill=color)
    return img


class VideoRecorder:
    """Collects RGB frames and writes an mp4 (H.264 through imageio-ffmpeg's bundled ffmpeg).

    Args:
        fps: frames per second of the output.
    """

    def __init__(self, fps: int = 20) -> None:
        self.fps = fps
        self.frames: list[np.ndarray] = []

    def add(self, rgb: np.ndarray) -> None:
        """Append an (H, W, 3) uint8 frame."""
        self.frames.append(np.asarray(rgb, dtype=np.uint8).copy())

    def save(self, path: str | Path) -> Path:
        """Write the frames to ``path`` (.mp4); returns the path. Raises ValueError when empty."""
        import imageio.v2 as imageio

        if not self.frames:
            raise ValueError("no frames recorded")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with imageio.get_writer(path, fps=self.fps, codec="libx264", quality=7, macro_block_size=8) as wr:
            for f in self.frames:
                wr.append_data(f)
        return path
