"""Bad input on every command: a one-line error naming the flag and what is valid, exit code 2, nothing run."""

from __future__ import annotations

import pytest

from hiwe.cli import COMMANDS, main, parse_command
from hiwe.commands.run import RunConfig
from hiwe.errors import ConfigError

BAD = [
    (["run", "--seed", "-1"], "--seed must be >= 0, got -1"),
    (["run", "--world.noisy_min_points", "0"], "--world.noisy_min_points >= 1"),
    (["run", "--suite", "robosuite", "--task", "Lift"], "suite 'robosuite' runs with --world.backend simulator"),
    (["train", "pointer", "--steps", "0"], "--steps must be >= 1"),
    (["train", "pointer", "--data", "nowhere"], "nowhere: no dataset here"),
    (["run", "--seed", "x"], "--seed:"),
    (["run", "--grasp_mode", "weld"], "--grasp_mode: invalid choice 'weld'; valid: friction, attach"),
    (["run", "--planner.openai.response_format", "xml"], "--planner.openai.response_format: invalid choice 'xml'"),
    (["run", "--pointer.qwen.model", "/ckpt"], "--pointer.qwen.model is set, but --pointer.backend is 'lite'"),
    (["run", "--pointer.n_points", "0"], "--pointer.n_points must be >= 1"),
    (["run", "--pointer.n_points", "2"], "--pointer.n_points must be >= 3 for the oracle"),
    (["run", "--pointer.oracle.erode", "-1"], "--pointer.oracle.erode must be >= 0"),
    (["run", "--pointer.backend", "qwen"], "needs a model: --pointer.qwen.model"),
    (["run", "--motion.max_joint_speed", "-1"], "--motion.max_joint_speed and --motion.rrt_timeout_s must be > 0"),
    (["point-eval", "--pointer.cameras", "front", "wrist"], "use --pointer.camera, not --pointer.cameras"),
    (["run", "--task", "nope"], "unknown task 'nope'; valid: "),
    (["run", "--planner.backend", "gpt-9"], "unknown planner 'gpt-9'; valid: "),
    (["run", "--frobnicate", "1"], "unrecognized arguments: --frobnicate 1"),
    (["run", "--config", "/no/such.yaml"], "--config /no/such.yaml: no such file"),
    (["plan", "--seed", "-3"], "--seed must be >= 0"),
    (["eval", "--episodes", "0"], "--seeds and --episodes must be >= 1"),
    (["eval", "--backend", "slurm"], "--backend: invalid choice 'slurm'; valid: local, ray, inline"),
    (["eval", "--workers", "0"], "--workers must be >= 1"),
    (["eval", "--preset", "no-such-preset"], "unknown preset 'no-such-preset'"),
    (["point-eval", "--dataset", "coco"],
     "--dataset: invalid choice 'coco'; valid: generated, pointing, roborefit, where2place"),
    (["point-eval", "--runs", "0"], "--runs and --scenes must be >= 1"),
    (["report"], "missing required argument(s): results"),
    (["report", "x", "--formats", "pdf"], "--formats: invalid choice 'pdf'"),
    (["tasks", "--seed", "-1"], "--seed must be >= 0"),
    (["frob"], "unknown command 'frob'; valid: run, plan"),
]


@pytest.mark.parametrize(("argv", "expected"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_is_one_line_naming_the_flag_with_exit_code_2(argv, expected, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert "\n" not in err and err.startswith("hiwe") and expected in err, err
    assert not list(tmp_path.iterdir())  # nothing ran, nothing was written


def test_yaml_file_gives_the_same_tree_and_flags_override_it(tmp_path):
    cfg_file = tmp_path / "run.yaml"
    cfg_file.write_text("task: put_block\nseed: 4\nhgm: {selection: random}\npointer: {cameras: [front, wrist]}\n"
                        "planner: {backend: openai, openai: {model: m, max_tokens: 99}}\n")
    name, cfg = parse_command(["run", "--config", str(cfg_file), "--seed", "7", "--planner.openai.model", "n"])
    assert name == "run" and isinstance(cfg, RunConfig)
    assert (cfg.task, cfg.seed, cfg.hgm.selection) == ("put_block", 7, "random")
    assert cfg.pointer.cameras == ("front", "wrist")
    assert (cfg.planner.backend, cfg.planner.openai.model, cfg.planner.openai.max_tokens) == ("openai", "n", 99)
    cfg_file.write_text("hgm: {selektion: random}\n")
    with pytest.raises(ConfigError, match="unrecognized arguments: --hgm.selektion"):
        parse_command(["run", "--config", str(cfg_file)])


def test_a_broken_yaml_file_is_a_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("hgm: [unclosed\n")
    assert main(["run", f"--config={bad}"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "not valid YAML" in err


def test_yaml_strings_that_look_like_flags_stay_values(tmp_path):
    f = tmp_path / "run.yaml"
    f.write_text('instruction: "--seed 3"\n')
    assert parse_command(["run", "--config", str(f)])[1].instruction == "--seed 3"


def test_string_values_stay_strings():
    _, cfg = parse_command(["run", "--instruction", "yes: put it on the green one"])
    assert cfg.instruction == "yes: put it on the green one"


def test_every_command_has_help(capsys):
    for name in COMMANDS:
        with pytest.raises(SystemExit) as e:
            parse_command([name, "--help"])
        assert e.value.code == 0
        out = capsys.readouterr().out
        assert f"hiwe {name}" in out


def test_each_default_is_shown_once_in_the_help(capsys):
    with pytest.raises(SystemExit):
        parse_command(["run", "--help"])
    out = capsys.readouterr().out
    assert out.count("(default: pick_and_lift)") == 1 and "(default: None) (default" not in out
    assert "--planner.openai.max_tokens" in out and "--planner.hf.max_tokens" in out
