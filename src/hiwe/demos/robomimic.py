"""robomimic HDF5 (one file per task), written with h5py, and read back.

Layout (specs/formats.md): group ``data`` with attributes ``total`` (frames over all demos) and ``env_args`` (JSON:
``env_name``, ``env_type``, ``env_kwargs``); per demo ``data/demo_<i>`` (attribute ``num_samples``) holding

- ``states`` (T, 1 + nq + nv): the PRIVILEGED simulator state [time, qpos, qvel] robomimic replays from;
- ``actions`` (T, 8) in [-1, 1]: the arm's joint set-points normalised by the joint limits
  (``2 (q - lo) / (hi - lo) - 1``; the limits are in ``env_args.env_kwargs.joint_limits``) and the gripper
  (-1 open, +1 closed, robosuite's sign);
- ``rewards`` (T,) (1 at the last frame: every written demo succeeded), ``dones`` (T,) (1 at the last frame);
- ``obs/<key>`` and ``next_obs/<key>`` (the next frame's; the last repeats itself): ``robot0_joint_pos``,
  ``robot0_joint_vel``, ``robot0_eef_pos``, ``robot0_eef_quat`` (x, y, z, w: robosuite's order),
  ``robot0_gripper_qpos`` (2,), ``<camera>_image`` (S, S, 3) uint8, ``<camera>_depth`` (S, S, 1) float32 metres;

and ``mask/train`` / ``mask/valid`` (demo names, a 90 / 10 split by seed order). ``env_type`` is 1 (robosuite)
for the robosuite suite; HiWE's own tasks are not robosuite environments, so their files train robomimic policies
from ``obs`` / ``actions`` but cannot be replayed by robomimic's environment wrappers.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from hiwe.demos.episode import Episode
from hiwe.errors import ConfigError
from hiwe.geometry.rotations import mat_to_quat, quat_to_mat


def _obs(ep: Episode) -> dict[str, np.ndarray]:
    T = ep.ee_pose
    wxyz = np.array([mat_to_quat(t[:3, :3]) for t in T])
    out = {"robot0_joint_pos": ep.joint_positions, "robot0_joint_vel": ep.joint_velocities,
           "robot0_eef_pos": T[:, :3, 3], "robot0_eef_quat": wxyz[:, [1, 2, 3, 0]],
           "robot0_gripper_qpos": np.column_stack([ep.finger_width / 2, -ep.finger_width / 2])}
    for c in ep.cameras:
        out[f"{c}_image"] = ep.rgb[c]
        out[f"{c}_depth"] = ep.depth[c][..., None]
    return out


def write_robomimic(episodes: Iterable[Episode], root: str | Path, *, suite: str = "hiwe") -> dict[str, Path]:
    """Write one ``<root>/<task>.hdf5`` per task (episodes read one at a time; each file replaced when complete);
    returns task -> file.

    Raises:
        ConfigError: an episode without its simulator state (robomimic's ``states``) or joint limits.
    """
    import h5py

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    open_files: dict[str, dict] = {}
    try:
        for ep in episodes:
            if ep.sim_state is None or ep.joint_limits is None:
                raise ConfigError(f"episode {ep.task}/{ep.seed} lacks its simulator state or joint limits; "
                                  "robomimic needs them")
            st = open_files.get(ep.task)
            if st is None:
                tmp = root / f".{ep.task}.hdf5.tmp"
                f = h5py.File(tmp, "w")
                limits = np.asarray(ep.joint_limits, float)
                env_args = {"env_name": ep.task, "env_type": 1 if suite == "robosuite" else 0,
                            "env_kwargs": {"hiwe_suite": suite, "robots": ["Panda"], "control_freq": ep.fps,
                                           "controller": "absolute joint-position set-points (normalised by "
                                                         "joint_limits) and a binary gripper",
                                           "joint_limits": limits.tolist(), "cameras": list(ep.cameras),
                                           "camera_size": ep.image_size}}
                f.create_group("data").attrs["env_args"] = json.dumps(env_args)
                st = open_files[ep.task] = {"file": f, "tmp": tmp, "names": [], "total": 0, "limits": limits}
            lo, hi = st["limits"][:, 0], st["limits"][:, 1]
            name = f"demo_{len(st['names'])}"
            g = st["file"]["data"].create_group(name)
            n = len(ep)
            g.attrs["num_samples"] = n
            g.attrs["hiwe"] = json.dumps({"seed": ep.seed, "source": ep.source, "instruction": ep.instruction,
                                          "keyframes": ep.keyframes, "artefacts": ep.artefacts})
            g.create_dataset("states", data=ep.sim_state)
            g.create_dataset("hiwe_time", data=ep.time)  # the frames' grid times (robomimic ignores it)
            arm = 2.0 * (ep.action_joints - lo) / (hi - lo) - 1.0
            grip = np.where(ep.action_gripper_open, -1.0, 1.0)
            g.create_dataset("actions", data=np.column_stack([np.clip(arm, -1, 1), grip]))
            done = np.zeros(n)
            done[-1] = 1.0
            g.create_dataset("rewards", data=done)
            g.create_dataset("dones", data=done.astype(np.int64))
            for key, v in _obs(ep).items():
                kw = {"compression": "gzip", "compression_opts": 1} if v.ndim >= 3 else {}
                g.create_dataset(f"obs/{key}", data=v, **kw)
                g.create_dataset(f"next_obs/{key}", data=np.concatenate([v[1:], v[-1:]]), **kw)
            st["total"] += n
            st["names"].append(name)
        files = {}
        for task, st in open_files.items():
            f, names = st["file"], st["names"]
            f["data"].attrs["total"] = st["total"]
            n_valid = len(names) // 10
            f.create_dataset("mask/train", data=np.array(names[:len(names) - n_valid], dtype="S"))
            f.create_dataset("mask/valid", data=np.array(names[len(names) - n_valid:], dtype="S"))
            f.close()
            st["tmp"].replace(root / f"{task}.hdf5")
            files[task] = root / f"{task}.hdf5"
        return files
    finally:
        for st in open_files.values():
            if st["file"].id.valid:
                st["file"].close()
                st["tmp"].unlink(missing_ok=True)


def read_robomimic(path: str | Path) -> list[Episode]:
    """The episodes of a file :func:`write_robomimic` wrote (actions de-normalised)."""
    import h5py

    out = []
    with h5py.File(path, "r") as f:
        env = json.loads(f["data"].attrs["env_args"])
        kw = env["env_kwargs"]
        lim = np.asarray(kw["joint_limits"])
        cams = tuple(kw["cameras"])
        for name in sorted(f["data"], key=lambda s: int(s.split("_")[1])):
            g = f["data"][name]
            meta = json.loads(g.attrs["hiwe"])
            o = {k: g["obs"][k][()] for k in g["obs"]}
            a = g["actions"][()]
            n = int(g.attrs["num_samples"])
            pose = np.array([np.eye(4) for _ in range(n)])
            pose[:, :3, :3] = [quat_to_mat(q[[3, 0, 1, 2]]) for q in o["robot0_eef_quat"]]
            pose[:, :3, 3] = o["robot0_eef_pos"]
            out.append(Episode(
                task=env["env_name"], seed=meta["seed"], instruction=meta["instruction"], source=meta["source"],
                fps=float(kw["control_freq"]), cameras=cams, rgb={c: o[f"{c}_image"] for c in cams},
                depth={c: o[f"{c}_depth"][..., 0] for c in cams}, K={}, T_world_camera={},
                time=g["hiwe_time"][()], joint_positions=o["robot0_joint_pos"],
                joint_velocities=o["robot0_joint_vel"], gripper_open=a[:, 7] < 0,
                finger_width=2 * o["robot0_gripper_qpos"][:, 0], ee_pose=pose,
                action_joints=(a[:, :7] + 1.0) / 2.0 * (lim[:, 1] - lim[:, 0]) + lim[:, 0],
                action_gripper_open=a[:, 7] < 0, keyframes=meta["keyframes"], artefacts=meta["artefacts"],
                sim_state=g["states"][()], joint_limits=lim))
    return out
