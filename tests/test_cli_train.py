"""``torchrl-coin train``: bad values are usage errors (exit 2) before any training or output."""

import pytest

from torchrl_coin.cli import main


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--other-actions-weight", "-1"], "other_actions_weight"),
        (["--dispersion-threshold", "nan"], "dispersion_threshold"),
        (["--steps", "0"], "--steps"),
        (["--env", "NoSuchEnv-v0"], "NoSuchEnv-v0"),
    ],
)
def test_bad_values_are_usage_errors(tmp_path, capsys, flags, message):
    out = tmp_path / "out"
    assert main(["train", *flags, "--out", str(out), "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()  # nothing written, not even a checkpoint


def test_an_optional_option_takes_none():
    import argparse

    from torchrl_coin._cli_args import add_dataclass_arguments, dataclass_kwargs
    from torchrl_coin.training import DQNConfig

    parser = argparse.ArgumentParser()
    add_dataclass_arguments(parser, DQNConfig)
    args = parser.parse_args(["--initial-fraction", "None", "--start-basis", "none"])
    got = dataclass_kwargs(args, DQNConfig)
    assert got["initial_fraction"] is None and got["start_basis"] is None
    assert DQNConfig(**got).initial_fraction is None
    args = parser.parse_args(["--initial-fraction", "0.5"])
    assert dataclass_kwargs(args, DQNConfig)["initial_fraction"] == 0.5
    with pytest.raises(SystemExit):
        parser.parse_args(["--initial-fraction", "abc"])
