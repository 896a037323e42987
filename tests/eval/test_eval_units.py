"""The evaluation harness without simulation: seeds, keys, the store, presets, the summary maths, the report files."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
from PIL import Image

from hiwe.cli import main, parse_command
from hiwe.errors import ConfigError
from hiwe.eval.config import SEED_STRIDE, EvalConfig, config_hash, episode_key, episode_seed
from hiwe.eval.presets import PRESETS, resolve_tasks, resolve_variants
from hiwe.eval.report import render
from hiwe.eval.store import ResultStore, read_records
from hiwe.eval.summary import summarize, text_report
from hiwe.pipeline import AgentConfig
from hiwe.planning.config import PlannerConfig


def test_episode_seeds_are_disjoint_per_group_and_reproducible():
    seeds = {episode_seed(s, e) for s in range(3) for e in range(25)}
    assert len(seeds) == 75
    assert episode_seed(0, 7) == 7 and episode_seed(2, 3) == 2 * SEED_STRIDE + 3
    with pytest.raises(ConfigError):
        episode_seed(0, SEED_STRIDE)


def test_config_hash_tracks_every_option_and_the_grasp_mode():
    a = AgentConfig()
    assert config_hash(a) == config_hash(AgentConfig())
    b = AgentConfig(hgm=dataclasses.replace(a.hgm, use_rgb=False))
    assert config_hash(a) != config_hash(b)
    assert config_hash(a, "friction") != config_hash(a, "attach")
    assert episode_key("abc", "put_block", 1, 2) == "abc/put_block/1/2"


def _rec(key, h="h1", task="put_block", seed=0, ep=0, success=True, stage=None, outcome=None, variant="HiWE"):
    return {"key": key, "config_hash": h, "variant": variant, "task": task, "seed": seed, "episode": ep,
            "success": success, "failed_stage": stage,
            "outcome": outcome or ("success" if success else "failure")}


def test_store_is_durable_repairs_a_torn_tail_dedupes_and_locks(tmp_path):
    with ResultStore(tmp_path) as st:
        st.append(_rec("a") | {"arr": np.arange(3), "x": np.float32(0.5)})
        st.append(_rec("b"))
    # a writer killed mid-line leaves a torn tail
    with open(tmp_path / "results.jsonl", "a") as f:
        f.write('{"key": "c", "succ')
    assert [r["key"] for r in read_records(tmp_path)] == ["a", "b"]
    with ResultStore(tmp_path) as st:
        assert set(st.records) == {"a", "b"} and st.records["a"]["arr"] == [0, 1, 2]
        st.append(_rec("b", success=False))  # a retried error: the last record wins
        assert len(st) == 2 and st.records["b"]["success"] is False
        with pytest.raises(ConfigError, match="in use by another run"):
            ResultStore(tmp_path)
    lines = (tmp_path / "results.jsonl").read_text().splitlines()
    assert all(json.loads(line) for line in lines) and len(lines) == 3


def test_hgm_preset_rows_are_the_paper_ablations():
    cfg = EvalConfig(preset="hgm-ablation", tasks=("put_block",))
    vs = resolve_variants(cfg)
    assert [v.name for v in vs] == ["HGM w/o rgb", "HGM w/o 3D point", "HGM w/o filter-C", "HGM w/o filter-N", "HGM"]
    assert vs[0].agent.hgm.use_rgb is False and vs[1].agent.hgm.use_points is False
    assert vs[2].agent.hgm.collision_filter is False and vs[3].agent.hgm.selection == "random"
    assert vs[4].agent == AgentConfig()
    assert len({v.config_hash for v in vs}) == 5
    assert resolve_tasks(cfg) == ["put_block"]
    only = resolve_variants(dataclasses.replace(cfg, variants=("HGM", "HGM w/o rgb")))
    assert [v.name for v in only] == ["HGM w/o rgb", "HGM"]
    with pytest.raises(ConfigError, match="no variant"):
        resolve_variants(dataclasses.replace(cfg, variants=("nope",)))


def test_presets_keep_the_run_options_and_the_variant_wins(tmp_path):
    cfg = EvalConfig(preset="hgm-ablation", tasks=("put_block",), pointer=dataclasses.replace(
        EvalConfig().pointer, n_points=3), hgm=dataclasses.replace(EvalConfig().hgm, use_rgb=False, n_candidates=99))
    vs = {v.name: v for v in resolve_variants(cfg)}
    assert all(v.agent.pointer.n_points == 3 and v.agent.hgm.n_candidates == 99 for v in vs.values())
    assert vs["HGM w/o 3D point"].agent.hgm.use_points is False


def test_planner_presets_set_the_llm_backends_ablation_and_the_rules_planner_refuses_them():
    llm = PlannerConfig(backend="openai")
    cfg = EvalConfig(preset="planner-ablation", tasks=("put_block",), planner=llm)
    for name, value in (("3DLLM-2D", "2d"), ("3DLLM-1point", "one_point"), ("3DLLM w/o obstacle", "no_obstacles")):
        sub = dataclasses.replace(cfg, variants=(name,))
        assert resolve_variants(sub)[0].agent.planner.openai.ablation == value
        with pytest.raises(ConfigError, match="no option 'ablation'"):  # rules has no such option
            resolve_variants(dataclasses.replace(sub, planner=PlannerConfig()))
    assert resolve_variants(dataclasses.replace(cfg, variants=("3DLLM",)))[0].agent == AgentConfig(planner=llm)


def test_preset_tasks_missing_from_the_registry_fail_clearly():
    from hiwe.tasks import TASKS

    cfg = EvalConfig(preset="hgm-ablation")
    if all(t in TASKS for t in PRESETS.get("hgm-ablation").tasks):
        assert resolve_tasks(cfg) == ["play_jenga", "take_umbrella"]
    else:
        with pytest.raises(ConfigError, match="--tasks"):
            resolve_tasks(cfg)
    assert resolve_tasks(EvalConfig(tasks=("all",))) == TASKS.names()
    with pytest.raises(ConfigError, match="unknown task"):
        resolve_tasks(EvalConfig(tasks=("no_such_task",)))


def test_pointer_preset_has_a_row_per_registered_pointer():
    from hiwe.perception import POINTERS

    vs = resolve_variants(EvalConfig(preset="pointer-ablation", tasks=("put_block",)))
    assert [v.agent.pointer.backend for v in vs] == POINTERS.names()


def test_cli_flags_come_from_the_dataclass_and_bad_presets_exit_2(tmp_path, capsys):
    name, cfg = parse_command(["eval", "--tasks", "put_block", "push_block", "--seeds", "2", "--episodes", "4",
                               "--workers", "2", "--hgm.use_rgb", "False", "--output_dir", str(tmp_path)])
    assert name == "eval" and isinstance(cfg, EvalConfig)
    assert cfg.tasks == ("put_block", "push_block") and cfg.seeds == 2 and cfg.workers == 2
    assert cfg.hgm.use_rgb is False
    assert main(["eval", "--preset", "no-such-preset", "--output_dir", str(tmp_path)]) == 2
    assert "unknown preset" in capsys.readouterr().err
    assert main(["eval", "--preset", "planner-ablation", "--variants", "3DLLM-2D", "--tasks", "put_block",
                 "--output_dir", str(tmp_path)]) == 2
    assert "no option 'ablation'" in capsys.readouterr().err
    assert not (tmp_path / "results.jsonl").exists() or not read_records(tmp_path)
    assert main(["presets"]) == 0
    assert "hgm-ablation" in capsys.readouterr().out


def _synthetic_records():
    """Variant A on two tasks x three seed groups x 4 episodes, B on one task; known rates."""
    recs = []
    # A / put_block: seed rates 100, 50, 75 -> mean 75, std 25
    # A / push_block: 50, 50, 50 -> 50 +- 0 ; task average per seed: 75, 50, 62.5 -> 62.5 +- 12.5
    wins = {("A", "put_block"): (4, 2, 3), ("A", "push_block"): (2, 2, 2), ("B", "put_block"): (0, 1, 2)}
    stages = ["grasp", "motion", None, "error"]
    for (v, task), by_seed in wins.items():
        for s, k in enumerate(by_seed):
            for e in range(4):
                ok = e < k
                stage = None if ok else stages[e % 4]
                recs.append(_rec(f"{v}/{task}/{s}/{e}", h=v, task=task, seed=s, ep=e, success=ok, stage=stage,
                                 outcome="success" if ok else ("error" if stage == "error" else "failure"),
                                 variant={"A": "HiWE", "B": "HGM w/o rgb"}[v]))
    return recs


def test_summary_maths_mean_std_over_seed_groups_and_failure_breakdown():
    s = summarize(_synthetic_records())
    a = s.cells[("A", "put_block")]
    assert a.rates == {0: 100.0, 1: 50.0, 2: 75.0} and a.mean == pytest.approx(75.0) and a.std == pytest.approx(25.0)
    assert a.text() == "75.00±25.00"
    assert s.cells[("A", "push_block")].text() == "50.00±0.00"
    assert s.average["A"].mean == pytest.approx(62.5) and s.average["A"].std == pytest.approx(12.5)
    assert s.average["B"].text() == "25.00±25.00"
    # A/put_block failures: seed 1 fails e=2 (None -> task_check), 3 (error); seed 2 fails e=3 (error)
    assert s.failures[("A", "put_block")] == {"task_check": 1, "error": 2}
    assert s.failures[("B", "put_block")] == {"grasp": 1, "motion": 2, "task_check": 3, "error": 3}
    assert s.categories() == ["grasp", "motion", "task_check", "error"]
    text = text_report(s)
    assert "| HiWE | 75.00±25.00 | 50.00±0.00 | 62.50±12.50 |" in text
    assert "| HGM w/o rgb | 25.00±25.00 | - | 25.00±25.00 |" in text


def test_report_writes_markdown_csv_and_pngs_with_the_right_numbers(tmp_path):
    pytest.importorskip("matplotlib")
    with ResultStore(tmp_path) as st:
        for r in _synthetic_records():
            st.append(r)
    files = render(tmp_path)
    assert set(files) == {"report.md", "success.csv", "success_by_seed.csv", "failures.csv",
                          "success_per_task.png", "failures_per_stage.png", "report.html"}
    md = files["report.md"].read_text()
    assert "| HiWE | 75.00±25.00 | 50.00±0.00 | 62.50±12.50 |" in md
    rows = list(csv.DictReader(open(files["success.csv"])))
    by = {(r["variant"], r["task"]): r for r in rows}
    assert float(by[("HiWE", "put_block")]["mean_pct"]) == pytest.approx(75.0)
    assert float(by[("HiWE", "put_block")]["std_pct"]) == pytest.approx(25.0)
    assert float(by[("HiWE", "task average")]["mean_pct"]) == pytest.approx(62.5)
    assert by[("HiWE", "put_block")]["seed_groups"] == "3" and by[("HiWE", "put_block")]["episodes"] == "12"
    seeds = list(csv.DictReader(open(files["success_by_seed.csv"])))
    assert [float(r["success_pct"]) for r in seeds if r["variant"] == "HiWE" and r["task"] == "put_block"] == \
        [100.0, 50.0, 75.0]
    fails = {(r["variant"], r["task"]): r for r in csv.DictReader(open(files["failures.csv"]))}
    assert fails[("HiWE", "put_block")]["error"] == "2" and fails[("HiWE", "put_block")]["task_check"] == "1"
    assert fails[("HiWE", "put_block")]["successes"] == "9"
    for name in ("success_per_task.png", "failures_per_stage.png"):
        img = Image.open(files[name])
        assert img.format == "PNG" and img.size[0] > 300 and img.size[1] > 200
        px = np.asarray(img.convert("RGB"))
        assert px.std() > 10  # something is drawn
    # hiwe report: the same files from the command line
    out = tmp_path / "rep2"
    assert main(["report", str(tmp_path / "results.jsonl"), "--output_dir", str(out), "--formats", "md", "csv"]) == 0
    assert (out / "report.md").read_text().count("75.00±25.00") == 1 and not (out / "success_per_task.png").exists()


def test_pointer_preset_keeps_each_backends_section_and_unused_sections_are_refused():
    from hiwe.perception.config import PointerConfig, QwenPointerConfig

    qwen = PointerConfig(qwen=QwenPointerConfig(model="/ckpt/pointvlm"))  # the oracle is the base backend
    vs = resolve_variants(EvalConfig(preset="pointer-ablation", tasks=("put_block",), pointer=qwen))
    by = {v.agent.pointer.backend: v.agent.pointer for v in vs}
    assert by["qwen"].qwen.model == "/ckpt/pointvlm"  # a variant selects it: allowed
    with pytest.raises(ConfigError, match="--pointer.qwen.model is set"):
        resolve_variants(EvalConfig(tasks=("put_block",), pointer=qwen))  # no variant selects qwen
