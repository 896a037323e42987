"""A recorded demonstration: what the robot saw and did at the control rate, and the recorder that captures it.

Frames and units (HiWE's conventions, :mod:`hiwe.types`): world = robot base frame, metres; poses (4, 4); RGB
(H, W, 3) uint8 top row first; depth (H, W) float32 metres, NaN where invalid; intrinsics (3, 3) OpenCV, pixels;
extrinsics ``T_world_camera`` (4, 4) camera-to-world, OpenCV camera axes (z forward, y down). Times are simulated
seconds from the episode's first frame.

What a real robot has is recorded per frame: its cameras (RGB-D, calibration), its joint state, its gripper and the
commands it was sent. The one exception, named as such: ``sim_state``, the simulator's full physics state (time,
qpos, qvel: object poses included), PRIVILEGED, kept only because robomimic's format replays episodes from it; no
policy or stage reads it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hiwe.demos.keyframes import keyframes as find_keyframes
from hiwe.errors import ConfigError
from hiwe.sim.cameras import FAR, NEAR

#: format version of the episode store (:meth:`Episode.save`); :meth:`Episode.load` refuses others
EPISODE_FORMAT = 1
#: the arrays of one frame and their per-frame shapes (``S``: image size, ``J``: 7 arm joints)
LOW_DIM = {"time": (), "joint_positions": (7,), "joint_velocities": (7,), "gripper_open": (), "finger_width": (),
           "ee_pose": (4, 4), "action_joints": (7,), "action_gripper_open": ()}


@dataclass
class Episode:
    """One demonstration (``T`` frames at ``fps``).

    Attributes:
        task, seed, instruction, source: what was run (``source``: ``hiwe`` = the agent, ``reference`` = the
            task's PRIVILEGED scripted solution).
        fps: recording rate, frames per simulated second.
        cameras: camera names, in order.
        rgb: camera -> (T, S, S, 3) uint8; depth: camera -> (T, S, S) float32 metres (NaN invalid).
        K: camera -> (3, 3) intrinsics at the recorded size; T_world_camera: camera -> (T, 4, 4) (the wrist moves).
        time: (T,) s, the frames' grid times ``k / fps`` (each captured at the first physics step at or after it);
            joint_positions, joint_velocities: (T, 7) rad, rad/s; gripper_open: (T,) bool, the last
            gripper command; finger_width: (T,) m; ee_pose: (T, 4, 4) TCP pose in the world frame.
        action_joints: (T, 7) the arm servos' set-points at the frame, rad; action_gripper_open: (T,) bool.
        keyframes: frame indices (:func:`hiwe.demos.keyframes.keyframes`).
        joint_limits: (7, 2) the arm's joint ranges, rad (robot model data; robomimic's action normalisation).
        sim_state: (T, 1 + nq + nv) PRIVILEGED simulator state [time, qpos, qvel] for replay (robomimic's
            ``states``), or None.
        artefacts: JSON data of how the episode was made (HiWE: points, plan, grasps; reference: its plan).
    """

    task: str
    seed: int
    instruction: str
    source: str
    fps: float
    cameras: tuple[str, ...]
    rgb: dict[str, np.ndarray]
    depth: dict[str, np.ndarray]
    K: dict[str, np.ndarray]
    T_world_camera: dict[str, np.ndarray]
    time: np.ndarray
    joint_positions: np.ndarray
    joint_velocities: np.ndarray
    gripper_open: np.ndarray
    finger_width: np.ndarray
    ee_pose: np.ndarray
    action_joints: np.ndarray
    action_gripper_open: np.ndarray
    keyframes: list[int] = field(default_factory=list)
    artefacts: dict[str, Any] = field(default_factory=dict)
    joint_limits: np.ndarray | None = None
    sim_state: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.time)

    @property
    def image_size(self) -> int:
        """Recorded image width = height, pixels."""
        return int(self.rgb[self.cameras[0]].shape[1])

    def meta(self) -> dict:
        """The episode's JSON data (everything but the arrays)."""
        return {"format": EPISODE_FORMAT, "task": self.task, "seed": self.seed, "instruction": self.instruction,
                "source": self.source, "fps": self.fps, "cameras": list(self.cameras), "frames": len(self),
                "image_size": self.image_size, "keyframes": list(self.keyframes), "artefacts": self.artefacts,
                "K": {c: self.K[c].tolist() for c in self.cameras},
                "joint_limits": None if self.joint_limits is None else np.asarray(self.joint_limits).tolist()}

    def save(self, directory: str | Path) -> Path:
        """Write ``episode.json`` and ``frames.npz`` (compressed; depth as uint16 0.1 mm, 0 = invalid) into
        ``directory`` (created)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        arrays = {k: getattr(self, k) for k in LOW_DIM}
        for c in self.cameras:
            arrays[f"rgb/{c}"] = self.rgb[c]
            arrays[f"depth/{c}"] = depth_to_u16(self.depth[c])
            arrays[f"T_world_camera/{c}"] = self.T_world_camera[c]
        if self.sim_state is not None:
            arrays["sim_state"] = self.sim_state
        np.savez_compressed(d / "frames.npz", **arrays)
        (d / "episode.json").write_text(json.dumps(self.meta(), indent=1))
        return d

    @classmethod
    def load(cls, directory: str | Path) -> Episode:
        """Read an episode written by :meth:`save`.

        Raises:
            ConfigError: no episode there, or one of an unknown format version.
        """
        d = Path(directory)
        if not (d / "episode.json").is_file() or not (d / "frames.npz").is_file():
            raise ConfigError(f"{d} holds no recorded episode (episode.json + frames.npz)")
        meta = json.loads((d / "episode.json").read_text())
        if meta.get("format") != EPISODE_FORMAT:
            raise ConfigError(f"{d}: episode format {meta.get('format')!r}, this hiwe reads {EPISODE_FORMAT}")
        with np.load(d / "frames.npz") as z:
            low = {k: z[k] for k in LOW_DIM}
            cams = tuple(meta["cameras"])
            rgb = {c: z[f"rgb/{c}"] for c in cams}
            depth = {c: depth_from_u16(z[f"depth/{c}"]) for c in cams}
            ext = {c: z[f"T_world_camera/{c}"] for c in cams}
            sim_state = z["sim_state"] if "sim_state" in z.files else None
        return cls(task=meta["task"], seed=int(meta["seed"]), instruction=meta["instruction"], source=meta["source"],
                   fps=float(meta["fps"]), cameras=cams, rgb=rgb, depth=depth,
                   K={c: np.asarray(meta["K"][c]) for c in cams}, T_world_camera=ext, keyframes=meta["keyframes"],
                   artefacts=meta["artefacts"], sim_state=sim_state,
                   joint_limits=None if meta.get("joint_limits") is None else np.asarray(meta["joint_limits"]), **low)


def depth_to_u16(depth: np.ndarray) -> np.ndarray:
    """Metres (NaN invalid) -> uint16 in 0.1 mm (0 = invalid; clipped to 6.5535 m)."""
    d = np.nan_to_num(np.asarray(depth, np.float64), nan=0.0)
    return np.clip(np.round(d * 1e4), 0, 65535).astype(np.uint16)


def depth_from_u16(raw: np.ndarray) -> np.ndarray:
    """:func:`depth_to_u16`'s inverse: float32 metres, NaN where 0."""
    d = raw.astype(np.float32) / 1e4
    d[raw == 0] = np.nan
    return d


class Recorder:
    """Records a simulated robot at ``fps`` (simulated time) from a per-physics-step callback.

    Pass the recorder as ``on_step``: its first call (right after the reset) starts the episode's clock and takes
    frame 0; it is then called with the world after every physics step and keeps the frames that fall on its
    ``1 / fps`` grid. :meth:`episode` packages them; :meth:`clear` readies it for the next episode.

    Args:
        world: the simulated world (its model, data, cameras).
        fps: frames per simulated second.
        image_size: rendered width = height, pixels (its own renderer; the perception cameras are not touched).
        cameras: which cameras (default: the world's).
    """

    def __init__(self, world: Any, *, fps: float = 10.0, image_size: int = 128,
                 cameras: tuple[str, ...] | None = None) -> None:
        from hiwe.sim.cameras import OffscreenRenderer, fovy_intrinsics

        if fps <= 0 or image_size < 8:
            raise ConfigError(f"--fps must be > 0 and --image_size >= 8, got {fps} and {image_size}")
        self.world, self.fps, self.size = world, float(fps), int(image_size)
        self.cameras = tuple(cameras or world.cameras)
        unknown = [c for c in self.cameras if c not in world.camera_ids]
        if unknown:
            raise ConfigError(f"unknown cameras {unknown}; this world has {', '.join(world.camera_ids)}")
        self._renderer = OffscreenRenderer(world.model, self.size)
        self.K = {c: fovy_intrinsics(world.model.cam_fovy[world.camera_ids[c]], self.size) for c in self.cameras}
        self._frames: list[dict] = []
        self._t0 = 0.0
        self._next = 0

    def clear(self) -> None:
        """Forget the recorded frames (the next call starts a new episode)."""
        self._frames, self._next = [], 0

    def __call__(self, world: Any) -> None:
        """The per-step callback: records a frame when the simulated time reaches the next grid point."""
        if not self._frames:
            self._t0 = float(world.data.time)
        t = float(world.data.time) - self._t0
        if t + 1e-9 < self._next / self.fps:
            return
        k = int(np.floor(t * self.fps + 1e-6))  # the grid point reached (captured within one physics step of it)
        self._next = k + 1
        self._frames.append(self.capture(world, k / self.fps))

    def capture(self, world: Any, t: float) -> dict:
        """One frame of ``world`` now, stamped ``t``: the low-dimensional fields of :data:`LOW_DIM`, ``sim_state``,
        and per camera ``rgb/<c>``, ``depth/<c>``, ``ext/<c>``."""
        d = world.data
        f: dict[str, Any] = {
            "time": t, "joint_positions": world.q, "joint_velocities": d.qvel[world.arm_dof].copy(),
            "gripper_open": bool(world.gripper_open), "finger_width": world.finger_width(), "ee_pose": world.tcp_pose(),
            "action_joints": d.ctrl[world.arm_act].copy(), "action_gripper_open": bool(world.gripper_open),
            "sim_state": np.concatenate([[d.time], d.qpos, d.qvel])}
        for c in self.cameras:
            rgb, depth, _ = self._renderer.rgbd(d, world.camera_ids[c], False)
            depth[(depth <= NEAR * 1.01) | (depth >= FAR * 0.99)] = np.nan  # as World.render
            f[f"rgb/{c}"], f[f"depth/{c}"], f[f"ext/{c}"] = rgb, depth, world.extrinsics(c)
        return f

    def episode(self, *, task: str, seed: int, instruction: str, source: str,
                artefacts: dict | None = None) -> Episode:
        """The recorded frames as an :class:`Episode` (keyframes found)."""
        if not self._frames:
            raise ConfigError("the recorder has no frames: pass it as on_step to the episode")
        fr = self._frames
        low = {k: np.array([f[k] for f in fr], dtype=bool if k.endswith("open") else np.float64) for k in LOW_DIM}
        ep = Episode(task=task, seed=int(seed), instruction=instruction, source=source, fps=self.fps,
                     cameras=self.cameras, rgb={c: np.stack([f[f"rgb/{c}"] for f in fr]) for c in self.cameras},
                     depth={c: np.stack([f[f"depth/{c}"] for f in fr]).astype(np.float32) for c in self.cameras},
                     K=dict(self.K), T_world_camera={c: np.stack([f[f"ext/{c}"] for f in fr]) for c in self.cameras},
                     artefacts=artefacts or {}, sim_state=np.stack([f["sim_state"] for f in fr]),
                     joint_limits=np.array(self.world.joint_limits, float), **low)
        ep.keyframes = find_keyframes(ep.gripper_open, ep.joint_velocities)
        return ep

    def close(self) -> None:
        """Release the renderer."""
        self._renderer.close()
