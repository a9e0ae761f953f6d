"""``torchrl-coin train`` and ``plot``: run folders, TorchRL loggers, COIN in the plots,
options generated from DQNConfig, bad input as one-line usage errors."""

import csv
import json
import math

import pytest

from torchrl_coin import _cli_train
from torchrl_coin.cli import main
from torchrl_coin.training import DQNConfig, train_dqn

SHORT = ["--steps", "300", "--learning-starts", "100", "--hidden", "16", "--no-progress"]
NAME = f"CartPole-v1__{DQNConfig().strategy}__0"


def _train(out, *extra):
    # a loose dispersion trigger so that COIN iterates within 300 steps
    return main(
        ["train", *SHORT, "--trigger", "dispersion", "--dispersion-threshold", "5",
         "--window", "2", "--out", str(out), *extra]
    )  # fmt: skip


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """Two identical ``train`` calls into one OUT folder (their stdout too)."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("runs")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert _train(out) == 0
        assert _train(out) == 0
    return out, buf.getvalue()


@pytest.mark.slow
def test_two_runs_get_two_folders_with_every_file(two_runs):
    out, stdout = two_runs
    dirs = sorted(out.iterdir())
    assert len(dirs) == 2 and all(d.name.startswith(NAME + "__") for d in dirs)
    for d in dirs:
        assert f"writing to {d}/" in stdout
        names = {p.name for p in d.iterdir()}
        assert {"returns.csv", "summary.json", "curve.png", "checkpoint.ckpt", "logs"} <= names
        summary = json.loads((d / "summary.json").read_text())
        assert summary["run"] == d.name and summary["coin_iterations"] >= 1


def test_overwrite_writes_one_fixed_folder(tmp_path):
    args = ["--overwrite", "--no-checkpoint", "--logger", "none", "--steps", "50"]
    assert _train(tmp_path, *args) == 0
    (tmp_path / NAME / "marker").write_text("x")
    assert _train(tmp_path, *args) == 0
    assert [d.name for d in tmp_path.iterdir()] == [NAME]
    assert (tmp_path / NAME / "summary.json").is_file()


def test_csv_logger_writes_returns_losses_and_coin_state_side_by_side(two_runs):
    run = sorted(two_runs[0].iterdir())[0]
    scalars = run / "logs" / NAME / "scalars"
    read = {}
    for name in ("train/episode_return", "train/loss", "coin/offset", "coin/iterations"):
        path = scalars / f"{name}.csv"
        assert path.is_file(), sorted(str(p.relative_to(scalars)) for p in scalars.rglob("*"))
        rows = [(int(s), float(v)) for s, v in csv.reader(path.open())]
        assert rows and all(math.isfinite(v) for _, v in rows)
        read[name] = rows
    summary = json.loads((run / "summary.json").read_text())
    # the logged returns are the run's returns, at the env steps where episodes ended
    with (run / "returns.csv").open() as fh:
        episodes = [(int(r["env_step"]), float(r["episode_return"])) for r in csv.DictReader(fh)]
    assert read["train/episode_return"] == episodes
    assert read["coin/iterations"][-1][1] == summary["coin_iterations"]
    assert read["coin/offset"][-1][1] == pytest.approx(summary["final_offset"])
    assert all(s >= 100 for s, _ in read["train/loss"])  # losses once learning began


@pytest.mark.slow
def test_logging_leaves_the_run_unchanged(tmp_path):
    from torchrl.record.loggers import CSVLogger

    cfg = DQNConfig(total_steps=400, learning_starts=100, hidden=(16,), seed=3)
    plain = train_dqn(cfg)
    logged = train_dqn(cfg, logger=CSVLogger("run", log_dir=str(tmp_path)), log_every=7)
    assert logged.episode_returns == plain.episode_returns
    assert logged.coin_history == plain.coin_history


def test_missing_logger_extra_is_a_usage_error(tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else real(name, *a)
    )
    assert _train(tmp_path / "out", "--logger", "wandb") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "torchrl-coin[wandb]" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "flags, words",
    [
        (["--env", "Pendulum-v1"], ["Pendulum-v1", "discrete actions"]),
        (["--seed", "-1"], ["seed", ">= 0"]),
        (["--hidden", "0"], ["hidden"]),
        (["--trigger-options", "[1]"], ["JSON object"]),
    ],
)
def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, flags, words):
    out = tmp_path / "out"
    try:
        code = main(["train", *flags, "--out", str(out), "--no-progress"])
    except SystemExit as stop:  # argparse's own type errors
        code = stop.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert all(w in err[-1] for w in words), err
    if "JSON" not in words[0]:
        assert len(err) == 1 and err[0].startswith("torchrl-coin train: error:")
    assert not out.exists()


@pytest.mark.slow
def test_resume_continues_the_newest_matching_run(tmp_path, capsys):
    assert main(["train", *SHORT, "--out", str(tmp_path)]) == 0
    (first,) = tmp_path.iterdir()
    assert main(["train", *SHORT, "--out", str(tmp_path), "--resume"]) == 0
    assert list(tmp_path.iterdir()) == [first]
    assert json.loads((first / "summary.json").read_text())["resumed_at"] == 300
    assert main(["train", *SHORT, "--seed", "5", "--out", str(tmp_path), "--resume"]) == 2
    assert "no checkpoint" in capsys.readouterr().err


def test_help_comes_from_the_config_fields(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--env-id ENV_ID, --env ENV_ID Gymnasium environment id. (default: CartPole-v1)" in text
    assert "--total-steps TOTAL_STEPS, --steps TOTAL_STEPS" in text
    assert "Polyak rate of the target network" in text
    assert "--scale-basis {reward,return}" in text and "--trigger-options JSON" in text
    assert "checkpoint.ckpt" in text and "MB" in text  # the checkpoint beside every run


def test_generated_options_reach_the_config(monkeypatch):
    seen = {}

    def fake_train(config, **kwargs):
        seen["config"], seen["kwargs"] = config, kwargs
        raise KeyboardInterrupt  # stop before anything is written

    monkeypatch.setattr("torchrl_coin.training.train_dqn", fake_train)
    code = main(
        ["train", "--env", "CartPole-v1", "--steps", "123", "--plain-offset", "--window", "4",
         "--trigger-options", '{"threshold": 0.2}', "--bonus-rule", "0.5", "--no-fast",
         "--hidden", "8", "8", "--out", "/nonexistent/x", "--no-progress", "--logger", "none"]
    )  # fmt: skip
    assert code == 1  # interrupted
    cfg = seen["config"]
    assert (cfg.total_steps, cfg.terminal, cfg.fast) == (123, "plain", False)
    assert (cfg.window, cfg.min_episodes_between, cfg.bonus_rule) == (4, 4, 0.5)
    assert cfg.trigger_options == {"threshold": 0.2} and cfg.hidden == (8, 8)
    assert cfg.lr == DQNConfig().lr  # not given: the dataclass's default
    assert seen["kwargs"]["progress"] is False


def test_progress_bar_only_on_a_terminal(monkeypatch):
    seen = []

    def fake_train(config, **kwargs):
        seen.append(kwargs["progress"])
        raise KeyboardInterrupt

    monkeypatch.setattr("torchrl_coin.training.train_dqn", fake_train)
    base = ["train", "--steps", "10", "--out", "/nonexistent/x", "--logger", "none"]
    for tty in (False, True):
        monkeypatch.setattr("sys.stderr.isatty", lambda tty=tty: tty)
        main(base)
    main([*base, "--progress"])
    assert seen == [False, True, True]


def test_plot_labels_runs_apart_and_marks_coin(two_runs, tmp_path, capsys, monkeypatch):
    run_a, run_b = sorted(two_runs[0].iterdir())
    # the same file name in two folders (plain CSVs, not run folders) stays two curves
    for src, dst in ((run_a, tmp_path / "x"), (run_b, tmp_path / "y")):
        dst.mkdir()
        (dst / "scores.csv").write_text((src / "returns.csv").read_text())
    figures = []
    import matplotlib.figure

    real_save = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(
        matplotlib.figure.Figure,
        "savefig",
        lambda self, *a, **k: (figures.append(self), real_save(self, *a, **k))[1],
    )
    png = tmp_path / "curves.png"
    args = [
        str(run_a),
        str(run_b),
        str(tmp_path / "x" / "scores.csv"),
        str(tmp_path / "y" / "scores.csv"),
    ]
    assert main(["plot", *args, "--out", str(png)]) == 0
    assert png.is_file() and "4 runs" in capsys.readouterr().out
    (fig,) = figures
    returns_ax, offset_ax = fig.axes
    labels = [t.get_text() for t in returns_ax.get_legend().get_texts()]
    curves = [lab for lab in labels if "COIN" not in lab]
    assert len(curves) == 4 and len(set(curves)) == 4
    assert run_a.name in curves and "scores" in curves and "y/scores" in curves
    iterations = json.loads((run_a / "summary.json").read_text())["coin_iterations"]
    vlines = [ln for ln in returns_ax.get_lines() if ln.get_linestyle() == ":"]
    assert len(vlines) >= iterations >= 1
    assert offset_ax.get_ylabel().startswith("COIN offset") and offset_ax.get_lines()


def test_plot_bad_input(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nope"), "--out", str(tmp_path / "c.png")]) == 2
    assert "no such run folder" in capsys.readouterr().err
    assert not (tmp_path / "c.png").exists()


def test_run_names_never_collide(tmp_path, monkeypatch):
    monkeypatch.setattr(_cli_train.time, "strftime", lambda fmt: "20261215-120000")
    first = _cli_train.fresh_run_dir(tmp_path, NAME)
    first.mkdir()
    second = _cli_train.fresh_run_dir(tmp_path, NAME)
    assert first.name == f"{NAME}__20261215-120000" and second.name.endswith("-2")


@pytest.mark.parametrize(
    ("flag", "now"),
    [
        ("--terminal-correction", "--terminal closed-form"),
        ("--no-terminal-correction", "--terminal plain"),
    ],
)
def test_removed_terminal_correction_flags_name_their_spelling(flag, now, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["train", flag, "--out", "/nonexistent/x"])
    assert exit_.value.code == 2
    assert f"{flag} was removed; use {now}" in capsys.readouterr().err
