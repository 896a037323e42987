"""What a Rerun recording (``--viz rerun``) costs an episode: wall time with and without it, file size.

    python benchmarks/bench_recording.py --tasks pick_and_lift put_block push_block --seeds 0 1 2 \\
        --write BENCHMARKS.md

Each (task, seed) runs twice in one process with the offline default agent, once plain and once recorded (the order
alternates between pairs so that warm-up favours neither), and the recorded episode must equal the plain one
(success, simulated time). The overhead is the ratio of the summed wall times, measured in this one run; the
issue's limit is 20 % of an episode's wall time. Writes section ``recording`` of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.env import TaskEnv  # noqa: E402
from hiwe.pipeline import AgentConfig, HiWEAgent  # noqa: E402
from hiwe.recording import RRD_FILE, EpisodeRecording  # noqa: E402


def _episode(agent, env, seed: int, path: Path | None) -> tuple[float, object, float]:
    """(wall s, result, recording finish s) of one episode, recorded to ``path`` when given."""
    t0 = time.perf_counter()
    rec = EpisodeRecording(path, f"{env.task.name}_seed{seed}") if path is not None else None
    result, art = agent.run_episode(env, seed, on_step=rec.on_step if rec is not None else None)
    t1 = time.perf_counter()
    if rec is not None:
        rec.log_episode(result, art)
        rec.close()
    return time.perf_counter() - t0, result, time.perf_counter() - t1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["pick_and_lift", "put_block", "push_block"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--write", default="")
    args = ap.parse_args()
    agent = HiWEAgent(AgentConfig())
    rows, plain_s, rec_s, sizes, finish = [], 0.0, 0.0, [], []
    with tempfile.TemporaryDirectory() as tmp:
        # once per process, the first recording imports rerun and starts its logging threads: timed on its own
        t0 = time.perf_counter()
        EpisodeRecording(Path(tmp) / "first" / RRD_FILE, "first").close()
        first = time.perf_counter() - t0
        for task in args.tasks:
            env = TaskEnv(task)
            try:
                # warm-up, plain then recorded: renderer and planner caches
                _episode(agent, env, args.seeds[0], None)
                _episode(agent, env, args.seeds[0], Path(tmp) / "warm" / RRD_FILE)
                for i, seed in enumerate(args.seeds):
                    path = Path(tmp) / f"{task}_{seed}" / RRD_FILE
                    order = [None, path] if i % 2 == 0 else [path, None]
                    out = {p is not None: _episode(agent, env, seed, p) for p in order}
                    (wp, rp, _), (wr, rr_, fin) = out[False], out[True]
                    if rp.success != rr_.success or abs(rp.sim_time_s - rr_.sim_time_s) > 1e-9:
                        raise SystemExit(f"{task} seed {seed}: the recorded episode differs from the plain one")
                    plain_s, rec_s = plain_s + wp, rec_s + wr
                    sizes.append(path.stat().st_size / 2**20)
                    finish.append(fin)
                    ok = "yes" if rp.success else "no"
                    rows.append(f"| {task} | {seed} | {ok} | {rp.sim_time_s:.1f} | {wp:.2f} | {wr:.2f} | "
                                f"{100 * (wr / wp - 1):+.1f} | {sizes[-1]:.1f} |")
            finally:
                env.close()
    overhead = 100 * (rec_s / plain_s - 1)
    cmd = " ".join(["python benchmarks/bench_recording.py", *sys.argv[1:]])
    body = "\n".join([
        "## Rerun recording cost (`--viz rerun`)", "",
        f"Command: `{cmd}` (commit {git_rev()}). Machine: {machine()}. Offline default agent (lite pointer, rules "
        "planner: scripted, sensor-only world); each episode run plain and recorded in the same process, alternating "
        "order, after one warm-up episode of each kind per task; the recorded episode equals the plain one (success, "
        "simulated time).", "",
        "| task | seed | success | simulated s | plain wall s | recorded wall s | overhead % | .rrd MB |",
        "|---|---|---|---|---|---|---|---|", *rows, "",
        f"**Overhead over all {len(rows)} episodes: {overhead:+.1f} % of the plain wall time** (sum of recorded / sum "
        f"of plain; the issue's limit is 20 %); once per process, the first recording also pays importing rerun and "
        f"starting its threads: {first:.2f} s (an empty recording opened and closed before any episode); logging "
        f"the stages and closing the file after the episode: median "
        f"{np.median(finish):.2f} s; recording size median {np.median(sizes):.1f} MB (4 cameras' RGB-D at 256 px, "
        "the fused cloud, 20 robot samples per simulated second)."])
    print(body)
    if args.write:
        write_section(args.write, "recording", body)


if __name__ == "__main__":
    main()
