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
