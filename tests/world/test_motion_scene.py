"""PerceivedScene: every voxel of a pointed object carries its label (its edges too), so a push may sweep it."""

from __future__ import annotations

import numpy as np

from hiwe.env import TaskEnv
from hiwe.outcome import EpisodeArtefacts
from hiwe.pipeline import HiWEAgent
from hiwe.tasks.base import Task


def test_a_pointed_objects_voxels_all_carry_its_label():
    env = TaskEnv("push_block")
    try:
        agent = HiWEAgent()  # the default: sensor-only world
        for seed in (8, 9):  # scenes where the block's edge points escaped its segmentation
            ins = env.reset(seed)
            obs, _ = agent.world_stage.observe(env.world, ins, seed)
            views = agent._point_views(agent._make_pointer(env), obs, ins, EpisodeArtefacts())
            _, _, motion = agent.world_stage.describe(env.world, obs, views, obstacles=True, seed=seed)
            grid = motion.grid
            occ, labels = grid.occupied_centres(), grid.labels[grid.occupied]
            p, R = Task.pose_of(env.world, "block")  # ground truth, used only to score
            local = (occ - p) @ R
            inside = np.all(np.abs(local[:, :2]) < env.task.BLOCK / 2 + 0.005, axis=1)
            assert inside.sum() > 50
            assert np.all(labels[inside] == grid.names.index("block") + 1), f"seed {seed}: unlabelled block voxels"
            # so the push's contact check sees nothing but the table there
            free = ~grid.is_occupied(occ[inside], ignore=["block", "target"])
            assert free.all()
    finally:
        env.close()
