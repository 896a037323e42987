"""The trained keyframe policy as an agent: ``hiwe eval --policy bc --checkpoint DIR`` (and ``hiwe run``).

Each step the agent renders the cameras the policy was trained on (at its image size: the robot's RGB-D and
calibration), fuses them into a cloud, and the policy predicts the next keyframe: TCP position, rotation, gripper
state, linear or not. The keyframe is executed by the same IK + OMPL motion stack as HiWE's plans (a waypoint,
then the gripper command); motions are collision-checked against the simulator's scene, which is PRIVILEGED (as
RLBench's planner is for RVT-2), except linear moves, which may touch objects. The episode ends when the task's
check succeeds (the environment's termination signal, as RLBench's), after ``max_keyframes`` keyframes, or at the
first motion failure.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from hiwe.errors import ConfigError, HiWEError, failure_from_exception, task_check_failure


def load_policy(checkpoint: str | Path):
    """(model in eval mode, its saved metadata) from a ``hiwe train bc`` output directory or ``policy.pt``.

    Raises:
        ConfigError: no policy there, or one of an unknown format version.
    """
    import torch

    from hiwe.bc.model import KeyframePolicy
    from hiwe.bc.train import POLICY_FORMAT

    path = Path(checkpoint).expanduser()
    path = path / "policy.pt" if path.is_dir() else path
    if not path.is_file():
        raise ConfigError(f"--checkpoint {checkpoint}: no policy.pt (train one with hiwe train bc)")
    data = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
        raise ConfigError(f"{path}: policy format {data.get('format') if isinstance(data, dict) else '?'!r}; this "
                          f"hiwe reads format {POLICY_FORMAT}")
    model = KeyframePolicy(**data["config"])
    model.load_state_dict(data["state_dict"])
    return model.eval(), data


def decode(model, batch: dict) -> list[dict]:
    """The model's predictions for a :func:`hiwe.bc.train.make_batch` batch: per sample ``position`` (3,) world
    metres, ``rotation`` (3, 3), ``open`` and ``linear`` (bool)."""
    import torch

    from hiwe.bc.model import decode_position
    from hiwe.bc.train import bins_rotation
    from hiwe.bc.views import SCENE_CENTER, SCENE_HALF

    with torch.no_grad():
        heat, rot, grip, lin = model(batch["views"], batch["words"], batch["offsets"], batch["state"])
    out = []
    for b in range(heat.shape[0]):
        idx = decode_position(heat[b].numpy().astype(np.float64))
        position = ((idx + 0.5) / model.res * 2 - 1) * SCENE_HALF + SCENE_CENTER
        out.append({"position": position, "rotation": bins_rotation(rot[b].argmax(-1).numpy(), model.rot_bins),
                    "open": bool(grip[b].argmax()), "linear": bool(lin[b].argmax())})
    return out


class BCAgent:
    """Runs episodes with a trained keyframe policy (the :class:`~hiwe.pipeline.HiWEAgent` interface).

    Args:
        config: the agent configuration; its ``checkpoint``, ``max_keyframes`` and ``motion`` are used.
    """

    def __init__(self, config) -> None:
        if not config.checkpoint:
            raise ConfigError("--policy bc needs --checkpoint DIR (a hiwe train bc output directory)")
        self.config = config
        self.model, self.meta = load_policy(config.checkpoint)
        self.cameras = tuple(self.meta["cameras"])
        self.image_size = int(self.meta["image_size"])
        self._recorder = None

    def run_episode(self, env, seed: int, *, instruction: str | None = None, on_frame=None, frame_every: int = 25,
                    on_step=None):
        """One episode (see the module docstring); returns (EpisodeResult, EpisodeArtefacts)."""
        from hiwe.bc.data import Sample
        from hiwe.bc.train import CLOUD_POINTS, make_batch
        from hiwe.bc.views import cloud_from_frames
        from hiwe.demos.episode import Recorder
        from hiwe.geometry.rotations import yaw_of
        from hiwe.motion.plan_executor import execute_plan
        from hiwe.outcome import EpisodeArtefacts, EpisodeResult, frame_stepper
        from hiwe.types import GripperCommand, Plan, Waypoint

        sampled = env.reset(seed)
        instruction = instruction or sampled
        world = env.world
        if self._recorder is None or self._recorder.world is not world:
            if self._recorder is not None:
                self._recorder.close()  # the renderer of the previous environment's model
            self._recorder = Recorder(world, image_size=self.image_size, cameras=self.cameras)
        rng = np.random.default_rng(seed)
        timings: dict[str, float] = {"observe": 0.0, "policy": 0.0, "motion": 0.0}
        step_cb = frame_stepper(on_step, on_frame, frame_every)
        if on_step is not None:
            on_step(world)
        sim0, failure, success, keys, ev = world.data.time, None, False, [], None
        for _ in range(self.config.max_keyframes):
            t0 = time.perf_counter()
            f, cams = self._recorder.capture(world, 0.0), self.cameras
            pts, cols = cloud_from_frames([f[f"rgb/{c}"] for c in cams], [f[f"depth/{c}"] for c in cams],
                                          [self._recorder.K[c] for c in cams], [f[f"ext/{c}"] for c in cams])
            if len(pts) > CLOUD_POINTS:
                keep = rng.choice(len(pts), CLOUD_POINTS, replace=False)
                pts, cols = pts[keep], cols[keep]
            tcp = world.tcp_pose()[:3, 3]
            sample = Sample(points=pts, colors=cols, instruction=instruction, gripper_open=bool(world.gripper_open),
                            tcp=tcp, target_position=tcp, target_rotation=np.eye(3), target_open=True,
                            target_linear=False, episode="")
            t1 = time.perf_counter()
            pred = decode(self.model, make_batch([sample], self.model.res, None))[0]
            t2 = time.perf_counter()
            R = pred["rotation"]
            keys.append({"position": pred["position"].round(4).tolist(), "approach": R[:, 2].round(3).tolist(),
                         "yaw_deg": round(yaw_of(R), 1), "open": pred["open"], "linear": pred["linear"]})
            plan = Plan(steps=(Waypoint(position=pred["position"], approach=R[:, 2], yaw_deg=yaw_of(R),
                                        linear=pred["linear"]),
                               GripperCommand.OPEN if pred["open"] else GripperCommand.CLOSE))
            try:
                execute_plan(world, plan, self.config.motion, rng=rng, on_step=step_cb, frame_every=1)
            except HiWEError as e:
                failure = failure_from_exception(e)
            timings["observe"] += t1 - t0
            timings["policy"] += t2 - t1
            timings["motion"] += time.perf_counter() - t2
            if failure is not None:
                break
            ev = env.evaluate()
            if ev.success:
                success = True
                break
        ev = env.evaluate() if ev is None or failure is not None else ev
        if failure is None and not success:
            failure = task_check_failure(ev.reason or f"not done after {self.config.max_keyframes} keyframes")
        info: dict[str, Any] = {**ev.info, "policy": "bc", "checkpoint": str(self.config.checkpoint),
                                "keyframes": keys, "grasp_mode": world.config.grasp_mode}
        result = EpisodeResult(task=env.task.name, seed=int(seed), instruction=instruction, success=success,
                               failure=failure, timings_s=timings, sim_time_s=float(world.data.time - sim0), info=info)
        return result, EpisodeArtefacts()
