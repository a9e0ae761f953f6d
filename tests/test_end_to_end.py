"""An end-to-end CartPole run of the example performs COIN iterations and writes its outputs."""

import csv
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore")
def test_example_cartpole_run_raises_the_offset(tmp_path):
    import dqn_coin

    args = dqn_coin.parse_args(
        [
            "--total-steps",
            "2500",
            "--learning-starts",
            "500",
            "--trigger",
            "one-shot",
            "--dispersion-threshold",
            "0.5",
            "--out",
            str(tmp_path),
            "--seed",
            "0",
        ]
    )
    result = dqn_coin.run(args, progress=False)
    assert result["iterations"] >= 1
    assert result["offset"] > 0.1  # raised above its start, eps_b
    path = dqn_coin.save(args, result)
    rows = list(csv.DictReader(path.open()))
    assert len(rows) == len(result["rows"]) > 10
    offsets = [float(r["offset"]) for r in rows]
    assert offsets == sorted(offsets)  # the offset only rises
    assert offsets[-1] <= result["offset"] + 1e-6
    assert (tmp_path / "CartPole-v1__dual-coin__0.png").stat().st_size > 1000


def test_example_rejects_unknown_strategy(capsys):
    import dqn_coin

    with pytest.raises(SystemExit):
        dqn_coin.parse_args(["--strategy", "ucb"])
    assert "--strategy" in capsys.readouterr().err
