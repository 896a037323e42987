"""``hiwe train data-scaling``: the whole sequence (collect, train per size, evaluate on held-out seeds, fit, write)
on a tiny configuration, and a rerun that finds every step done."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("torch")

from hiwe.bc.study import DataScalingConfig, fit_slope, run_study  # noqa: E402
from hiwe.errors import ConfigError  # noqa: E402


def test_the_fit_is_least_squares():
    sizes = [5, 10, 20, 50]
    slope, icpt = fit_slope(sizes, [10 + 0.5 * n for n in sizes])
    assert slope == pytest.approx(0.5) and icpt == pytest.approx(10.0)
    slope, _ = fit_slope(sizes, [20, 10, 40, 30])
    assert slope == pytest.approx(np.polyfit(sizes, [20, 10, 40, 30], 1)[0])
    assert np.isnan(fit_slope([5], [10.0])[0])


def test_the_study_runs_end_to_end_and_resumes(tmp_path):
    cfg = DataScalingConfig(tasks=("pick_and_lift",), sizes=(1, 2), sources=("reference",), eval_episodes=1,
                            steps=2, batch=2, image_size=32, max_keyframes=1, output_dir=str(tmp_path / "s"),
                            progress=False)
    summary = run_study(cfg, log=lambda *_: None)
    by = summary["table"]["reference"]
    assert sorted(by) == [1, 2] and all(by[n]["episodes"] == 1 for n in by)
    assert np.isfinite(summary["fits"]["reference"]["slope_pct_per_demo"])
    assert summary["fits"]["reference"]["paper_slope"] == 0.156
    md = (tmp_path / "s" / "scaling.md").read_text()
    assert "| reference | 2 |" in md and "PRIVILEGED" in md and (tmp_path / "s" / "scaling.png").is_file()
    for n in (1, 2):
        rep = json.loads((tmp_path / "s" / "policies" / f"reference_{n}" / "report.json").read_text())
        assert rep["train_demos"] == n
    rows = (tmp_path / "s" / "eval" / "reference_2.jsonl").read_text()
    assert json.loads(rows.splitlines()[0])["seed"] == 100_000  # held out: never a collection seed
    mtime = (tmp_path / "s" / "policies" / "reference_2" / "policy.pt").stat().st_mtime
    again = run_study(cfg, log=lambda *_: None)
    assert again["table"] == summary["table"]
    assert (tmp_path / "s" / "eval" / "reference_2.jsonl").read_text() == rows  # no episode run twice
    assert (tmp_path / "s" / "policies" / "reference_2" / "policy.pt").stat().st_mtime == mtime
    # more steps: the policies are trained again (the old ones kept aside) and evaluated again, once each
    third = run_study(replace(cfg, steps=3), log=lambda *_: None)
    assert (tmp_path / "s" / "policies" / "reference_2.stale1" / "policy.pt").stat().st_mtime == mtime
    assert json.loads((tmp_path / "s" / "policies" / "reference_2" / "report.json").read_text())["steps"] == 3
    assert all(third["table"]["reference"][n]["episodes"] == 1 for n in (1, 2))
    assert len((tmp_path / "s" / "eval" / "reference_2.jsonl").read_text().splitlines()) == 2
    with pytest.raises(ConfigError, match="--sources"):
        DataScalingConfig(sources=("rlbench",))
