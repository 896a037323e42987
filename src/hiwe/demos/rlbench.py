"""The RLBench / PerAct episode layout (what RVT-2 and PerAct train on), written without RLBench, and read back.

Layout (specs/formats.md)::

    <root>/<task>/all_variations/episodes/episode<N>/
        low_dim_obs.pkl              # a pickled rlbench.demo.Demo of rlbench.backend.observation.Observation
        variation_number.pkl         # int
        variation_descriptions.pkl   # list of str (the episode's instruction)
        <camera>_rgb/<i>.png         # RGB
        <camera>_depth/<i>.png       # depth in [near, far] as 24-bit RGB (scale 2**24 - 1)
    <root>/<task>/hiwe_info.json     # this project's note: frames, units, scene bounds of the data, episode seeds

The pickle names RLBench's own classes (``rlbench.demo.Demo``, ``rlbench.backend.observation.Observation``), so
where RLBench is installed it unpickles into real RLBench objects; here :func:`read_rlbench` maps those names onto
stand-ins. Each observation carries what RLBench's low-dimensional record does: ``joint_positions``,
``joint_velocities``, ``gripper_open`` (1.0 / 0.0), ``gripper_pose`` (x, y, z, qx, qy, qz, qw: RLBench's order),
``gripper_matrix``, ``gripper_joint_positions``, ``ignore_collisions`` (0.0: this motion stack always checks
collisions) and ``misc`` (per camera ``<camera>_camera_extrinsics`` (4, 4), ``_intrinsics`` (3, 3), ``_near``,
``_far``; and ``joint_position_action``, the arm's commanded set-points); images and ``task_low_dim_state`` (the
simulator's ground truth) are None.

Positions are in HiWE's world frame (the robot base), not RLBench's (which puts the table top near z = 0.75 m):
RVT-2 / PerAct users set their scene bounds from ``hiwe_info.json``'s ``scene_bounds``. Invalid depth (NaN) is
written as ``far``.
"""

from __future__ import annotations

import json
import pickle
import shutil
import sys
import types
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from hiwe.demos.episode import Episode
from hiwe.errors import ConfigError
from hiwe.geometry.rotations import mat_to_quat
from hiwe.sim.cameras import FAR, NEAR

DEPTH_SCALE = 2**24 - 1


class Demo:
    """Stand-in for ``rlbench.demo.Demo``: ``_observations`` (list of Observation), ``random_seed``."""

    def __init__(self, observations: list, random_seed=None, num_reset_attempts=None) -> None:
        self._observations = observations
        self.random_seed = random_seed
        self.num_reset_attempts = num_reset_attempts

    def __len__(self) -> int:
        return len(self._observations)

    def __getitem__(self, i: int):
        return self._observations[i]


class Observation:
    """Stand-in for ``rlbench.backend.observation.Observation`` (attributes as RLBench's)."""

    def __init__(self, **kw) -> None:
        self.__dict__.update(kw)


_RLBENCH = {("rlbench.demo", "Demo"): Demo, ("rlbench.backend.observation", "Observation"): Observation}
_CAMERA_FIELDS = ("rgb", "depth", "mask", "point_cloud")


def _dump(obj, file: Path) -> None:
    """Pickle ``obj`` naming RLBench's classes for the stand-ins."""
    added: list[str] = []
    try:
        for (module, name), cls in _RLBENCH.items():
            cls.__module__, cls.__qualname__ = module, name
            parts = module.split(".")
            for k in range(1, len(parts) + 1):  # the package and its modules, only where RLBench is absent
                mod = ".".join(parts[:k])
                if mod not in sys.modules:
                    sys.modules[mod] = types.ModuleType(mod)
                    added.append(mod)
            if module in added:
                setattr(sys.modules[module], name, cls)
        with open(file, "wb") as f:
            pickle.dump(obj, f, protocol=4)
    finally:
        for module in added:
            sys.modules.pop(module, None)
        for cls in _RLBENCH.values():
            cls.__module__, cls.__qualname__ = __name__, cls.__name__


class _Unpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) in _RLBENCH:
            return _RLBENCH[(module, name)]
        if module.startswith(("numpy", "builtins", "collections")):
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"low_dim_obs.pkl names {module}.{name}, which this reader does not load")


def depth_to_rgb(depth: np.ndarray, near: float, far: float) -> np.ndarray:
    """(H, W) metres (NaN invalid) -> (H, W, 3) uint8: (depth - near) / (far - near) in [0, 1] as a 24-bit integer
    (R the most significant byte), as RLBench stores depth."""
    d = np.nan_to_num(np.asarray(depth, np.float64), nan=far)
    x = np.round(np.clip((d - near) / (far - near), 0.0, 1.0) * DEPTH_SCALE).astype(np.uint32)
    return np.stack([(x >> 16) & 255, (x >> 8) & 255, x & 255], axis=-1).astype(np.uint8)


def rgb_to_depth(rgb: np.ndarray, near: float, far: float) -> np.ndarray:
    """:func:`depth_to_rgb`'s inverse, float32 metres."""
    x = rgb.astype(np.uint32)
    v = ((x[..., 0] << 16) | (x[..., 1] << 8) | x[..., 2]).astype(np.float64) / DEPTH_SCALE
    return (near + v * (far - near)).astype(np.float32)


def _observation(ep: Episode, i: int) -> Observation:
    T = ep.ee_pose[i]
    w, x, y, z = mat_to_quat(T[:3, :3])
    misc: dict = {"joint_position_action": ep.action_joints[i].copy(), "hiwe_time": float(ep.time[i]),
                  "hiwe_finger_width": float(ep.finger_width[i]),
                  "hiwe_gripper_command_open": bool(ep.action_gripper_open[i])}
    for c in ep.cameras:
        misc[f"{c}_camera_extrinsics"] = ep.T_world_camera[c][i].copy()
        misc[f"{c}_camera_intrinsics"] = ep.K[c].copy()
        misc[f"{c}_camera_near"], misc[f"{c}_camera_far"] = NEAR, FAR
    kw = {f"{c}_{f}": None for c in ("left_shoulder", "right_shoulder", "overhead", "wrist", "front")
          for f in _CAMERA_FIELDS}
    width = float(ep.finger_width[i])
    kw |= {"joint_velocities": ep.joint_velocities[i].copy(), "joint_positions": ep.joint_positions[i].copy(),
           "joint_forces": None, "gripper_open": 1.0 if ep.gripper_open[i] else 0.0,
           "gripper_pose": np.array([*T[:3, 3], x, y, z, w]), "gripper_matrix": T.copy(),
           "gripper_joint_positions": np.array([width / 2, width / 2]), "gripper_touch_forces": None,
           "task_low_dim_state": None, "ignore_collisions": 0.0, "misc": misc}
    return Observation(**kw)


def write_rlbench(episodes: Iterable[Episode], root: str | Path) -> Path:
    """Write ``episodes`` (read one at a time) in the RLBench layout under ``root``, each task's folder replaced
    when all its episodes are written; returns ``root``."""
    from PIL import Image

    root = Path(root)
    tasks: dict[str, dict] = {}
    for ep in episodes:
        st = tasks.get(ep.task)
        if st is None:
            tmp = root / f".{ep.task}.tmp"
            shutil.rmtree(tmp, ignore_errors=True)
            st = tasks[ep.task] = {"tmp": tmp, "variations": {}, "lo": np.full(3, np.inf), "hi": np.full(3, -np.inf),
                                   "episodes": [], "first": ep}
        n = len(st["episodes"])
        d = st["tmp"] / "all_variations" / "episodes" / f"episode{n}"
        for c in ep.cameras:
            (d / f"{c}_rgb").mkdir(parents=True)
            (d / f"{c}_depth").mkdir(parents=True)
            for i in range(len(ep)):
                Image.fromarray(ep.rgb[c][i]).save(d / f"{c}_rgb" / f"{i}.png", compress_level=1)
                Image.fromarray(depth_to_rgb(ep.depth[c][i], NEAR, FAR)).save(d / f"{c}_depth" / f"{i}.png",
                                                                             compress_level=1)
        _dump(Demo([_observation(ep, i) for i in range(len(ep))], random_seed=ep.seed), d / "low_dim_obs.pkl")
        with open(d / "variation_number.pkl", "wb") as f:
            pickle.dump(st["variations"].setdefault(ep.instruction, len(st["variations"])), f)
        with open(d / "variation_descriptions.pkl", "wb") as f:
            pickle.dump([ep.instruction], f)
        st["lo"] = np.minimum(st["lo"], ep.ee_pose[:, :3, 3].min(0))
        st["hi"] = np.maximum(st["hi"], ep.ee_pose[:, :3, 3].max(0))
        st["episodes"].append({"episode": n, "seed": ep.seed, "source": ep.source, "keyframes": ep.keyframes,
                               "artefacts": ep.artefacts})
    for task, st in tasks.items():
        first = st["first"]
        info = {"writer": "hiwe", "frame": "HiWE world = robot base frame, metres (not RLBench's world frame)",
                "scene_bounds": [*np.round(st["lo"] - 0.15, 3).tolist(), *np.round(st["hi"] + 0.15, 3).tolist()],
                "scene_bounds_note": "the end effector's range over these episodes, 0.15 m margin",
                "image_size": first.image_size, "fps": first.fps, "cameras": list(first.cameras),
                "depth": f"24-bit RGB PNG of (depth - near) / (far - near), near {NEAR} m, far {FAR} m; invalid = far",
                "episodes": st["episodes"]}
        (st["tmp"] / "hiwe_info.json").write_text(json.dumps(info, indent=1))
        shutil.rmtree(root / task, ignore_errors=True)
        st["tmp"].rename(root / task)
    return root


def read_rlbench(root: str | Path, task: str) -> list[Episode]:
    """The episodes of ``task`` that :func:`write_rlbench` wrote under ``root``.

    Raises:
        ConfigError: no such task folder.
    """
    from PIL import Image

    from hiwe.demos.keyframes import keyframes

    base = Path(root) / task
    if not (base / "hiwe_info.json").is_file():
        raise ConfigError(f"{base} is not a task folder this writer made (no hiwe_info.json)")
    info = json.loads((base / "hiwe_info.json").read_text())
    cams = tuple(info["cameras"])
    out = []
    for meta in info["episodes"]:
        d = base / "all_variations" / "episodes" / f"episode{meta['episode']}"
        with open(d / "low_dim_obs.pkl", "rb") as f:
            demo = _Unpickler(f).load()
        with open(d / "variation_descriptions.pkl", "rb") as f:
            instruction = pickle.load(f)[0]
        obs = demo._observations
        n = len(obs)
        g = np.array([o.gripper_open > 0.5 for o in obs])
        qd = np.array([o.joint_velocities for o in obs])
        out.append(Episode(
            task=task, seed=int(demo.random_seed), instruction=instruction, source=meta["source"], fps=info["fps"],
            cameras=cams,
            rgb={c: np.stack([np.asarray(Image.open(d / f"{c}_rgb" / f"{i}.png")) for i in range(n)]) for c in cams},
            depth={c: np.stack([rgb_to_depth(np.asarray(Image.open(d / f"{c}_depth" / f"{i}.png")),
                                             obs[i].misc[f"{c}_camera_near"], obs[i].misc[f"{c}_camera_far"])
                                for i in range(n)]) for c in cams},
            K={c: obs[0].misc[f"{c}_camera_intrinsics"] for c in cams},
            T_world_camera={c: np.stack([o.misc[f"{c}_camera_extrinsics"] for o in obs]) for c in cams},
            time=np.array([o.misc["hiwe_time"] for o in obs]),
            joint_positions=np.array([o.joint_positions for o in obs]),
            joint_velocities=qd, gripper_open=g, finger_width=np.array([o.misc["hiwe_finger_width"] for o in obs]),
            ee_pose=np.stack([o.gripper_matrix for o in obs]),
            action_joints=np.array([o.misc["joint_position_action"] for o in obs]),
            action_gripper_open=np.array([o.misc["hiwe_gripper_command_open"] for o in obs]),
            keyframes=keyframes(g, qd), artefacts=meta["artefacts"]))
    return out
