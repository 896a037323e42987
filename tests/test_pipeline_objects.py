"""End to end on the object tasks: the default pipeline (the lite pointer, trained here; planner rules, scripted;
HGM; the sensor-only world) on seeds 0..9 (slow tier).

Minimum successes are the default's successes on these seeds (seed group 0 of ``benchmarks/bench_table1.py`` at
c2cfd4c: play_jenga 9, insert_block 9, take_umbrella 10, put_knife 10, sort_mustard 10, pickup_cup 5) less one
or two episodes; Pickup_cup's are low because HGM's antipodal sampler rarely finds a grasp across the cup's thin wall
(with the PRIVILEGED oracle pointer it also made 5 of 10 at d17834b).
"""

from __future__ import annotations

import pytest

from hiwe.env import TaskEnv
from hiwe.pipeline import HiWEAgent

MIN_OF_10 = {"play_jenga": 8, "insert_block": 8, "take_umbrella": 9, "put_knife": 9, "sort_mustard": 9,
             "pickup_cup": 4}


@pytest.mark.slow
@pytest.mark.parametrize("task", sorted(MIN_OF_10))
def test_pipeline_on_the_object_tasks(task):
    env = TaskEnv(task)
    try:
        results = [HiWEAgent().run_episode(env, seed)[0] for seed in range(10)]
    finally:
        env.close()
    n = sum(r.success for r in results)
    failures = [(r.seed, r.failed_stage, r.failure_reason[:120]) for r in results if not r.success]
    assert n >= MIN_OF_10[task], f"{task}: {n}/10; failures: {failures}"
