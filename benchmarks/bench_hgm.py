"""HGM speed on rendered scenes: median fusion time and median grasp time over N random tabletop scenes.

Each scene: a 5 cm target cube and two distractor blocks at random positions and yaws on the table, the four
256 x 256 RGB-D cameras rendered, fused (4 mm voxels), and HGM (default config) asked for a grasp on the target
from 8 of its mask pixels in the front camera (lifted with the depth), as the pipeline's pointer + lifting would.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_hgm.py [--scenes 20] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from scipy import ndimage  # noqa: E402

from hiwe.errors import GraspError  # noqa: E402
from hiwe.geometry.camera import deproject  # noqa: E402
from hiwe.geometry.cloud import fuse_frames  # noqa: E402
from hiwe.geometry.lifting import scene_object  # noqa: E402
from hiwe.geometry.rotations import yaw_quat  # noqa: E402
from hiwe.grasping.hgm import HGM, HGMConfig  # noqa: E402
from hiwe.sim.world import WorldBuilder  # noqa: E402

BLOCKS = {  # name: (half sizes, rgba)
    "target": ((0.025, 0.025, 0.025), (1.0, 0.0, 0.0, 1.0)),
    "distractor a": ((0.02, 0.04, 0.03), (0.0, 0.0, 1.0, 1.0)),
    "distractor b": ((0.03, 0.03, 0.02), (0.0, 0.6, 0.0, 1.0)),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    b = WorldBuilder()
    for i, (name, (half, rgba)) in enumerate(BLOCKS.items()):
        body = b.add_body(name, pos=[0.3, -0.2 + 0.2 * i, half[2]])
        body.add_freejoint()
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half), rgba=list(rgba), mass=0.1)
    world = b.build()
    m, d = world.model, world.data
    qadr = {n: m.jnt_qposadr[m.body_jntadr[world.entity_bodies(n)[0]]] for n in BLOCKS}
    hgm = HGM(HGMConfig())
    rng = np.random.default_rng(args.seed)
    t_fuse, t_grasp, errors, scores, failures, sizes = [], [], [], [], 0, []
    for _ in range(args.scenes):
        # Random non-overlapping placements in front of the robot.
        placed: list[np.ndarray] = []
        for name, (half, _) in BLOCKS.items():
            while True:
                xy = rng.uniform([0.25, -0.2], [0.55, 0.2])
                if all(np.linalg.norm(xy - p) > 0.11 for p in placed):
                    break
            placed.append(xy)
            d.qpos[qadr[name] : qadr[name] + 7] = [*xy, half[2], *yaw_quat(rng.uniform(-np.pi, np.pi))]
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        obs = world.observe("pick up the red cube")
        front = obs.cameras["front"]
        mask = ndimage.binary_erosion(front.mask("target"), iterations=1)
        vv, uu = np.nonzero(mask)
        if len(uu) < 3:
            print("  target hidden from the front camera; scene skipped")
            continue
        k = rng.choice(len(uu), size=min(8, len(uu)), replace=False)
        pts = deproject(np.stack([uu[k], vv[k]], axis=1), front.depth[vv[k], uu[k]], front.K, front.T_world_camera)
        obj = scene_object("target", pts)

        t0 = time.perf_counter()
        cloud = fuse_frames(obs.cameras.values())
        t1 = time.perf_counter()
        try:
            g = hgm.grasp(obj, cloud)
        except GraspError as e:
            failures += 1
            print(f"  grasp failed: {e}")
            continue
        finally:
            t2 = time.perf_counter()
            t_fuse.append(t1 - t0)
            t_grasp.append(t2 - t1)
            sizes.append(len(cloud))
        errors.append(np.linalg.norm(g.pose[:3, 3] - d.xpos[world.entity_bodies("target")[0]]))
        scores.append(g.score)
    world.close()

    ms = lambda xs: 1000.0 * float(np.median(xs))  # noqa: E731
    print(f"HGM benchmark: {args.scenes} scenes, 4 cameras x {world.config.image_size}^2, voxel 4 mm, "
          f"{os.cpu_count()} CPUs")
    print(f"  fused cloud: median {int(np.median(sizes))} points")
    print(f"  fusion:      median {ms(t_fuse):6.1f} ms   (max {1000 * max(t_fuse):6.1f})")
    print(f"  grasp:       median {ms(t_grasp):6.1f} ms   (max {1000 * max(t_grasp):6.1f})")
    print(f"  total:       median {ms(np.add(t_fuse, t_grasp)):6.1f} ms")
    if errors:
        print(f"  grasp centre to the pointed centre (Grasp.score): median {1000 * np.median(scores):.1f} mm, "
              f"max {1000 * max(scores):.1f} mm")
        print(f"  grasp TCP to the true cube centre: median {1000 * np.median(errors):.1f} mm, "
              f"max {1000 * max(errors):.1f} mm; failures {failures}/{args.scenes}")


if __name__ == "__main__":
    main()
