"""Every script in ``examples/`` runs from its ``main`` at a smoke size (the Ray one in
test_ray.py, which starts Ray), and says what to install when an extra is missing."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
sys.path.insert(0, str(EXAMPLES))


@pytest.mark.filterwarnings("ignore")
def test_dqn_coin_main_trains_and_writes_its_outputs(tmp_path, capsys):
    import dqn_coin

    dqn_coin.main(
        ["--total-steps", "300", "--learning-starts", "100", "--out", str(tmp_path), "--seed", "1"]
    )
    out = capsys.readouterr().out.strip().splitlines()[-1]  # after TorchRL's own log lines
    assert out.startswith("CartPole-v1 dual-coin seed 1: ")
    rows = list(csv.DictReader((tmp_path / "CartPole-v1__dual-coin__1.csv").open()))
    assert len(rows) >= 5  # random-ish CartPole episodes last tens of steps
    assert f"{len(rows)} episodes" in out
    assert sum(int(float(r["episode_return"])) for r in rows) <= 300
    assert (tmp_path / "CartPole-v1__dual-coin__1.png").stat().st_size > 1000


@pytest.mark.filterwarnings("ignore")
def test_dqn_trainer_coin_main_trains(capsys):
    import dqn_trainer_coin

    dqn_trainer_coin.main(["--total-steps", "600", "--seed", "0"])
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("COIN iterations 0, offset ")
    # the controller acted: learning began, so the start offset was set from the data
    # (CartPole's median reward, 1, above the 0.5 floor), replacing eps_b = 0.1
    assert "offset 1.000," in line
    assert int(line.rsplit("episodes ", 1)[1]) >= 10


def test_examples_state_their_default_run_time():
    for script in sorted(EXAMPLES.glob("*.py")):
        doc = script.read_text().split('"""', 2)[1]
        assert "minute" in doc, (
            f"{script.name}: the docstring should say how long the default run takes"
        )


def test_ray_example_without_ray_names_the_extra():
    # a Python where `import ray` fails, as on a machine without the [ray] extra
    code = (
        "import runpy, sys; sys.modules['ray'] = None; "
        f"sys.argv = ['dqn_coin_ray.py']; runpy.run_path({str(EXAMPLES / 'dqn_coin_ray.py')!r}, "
        "run_name='__main__')"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
    )
    assert done.returncode == 1
    assert done.stderr.strip().splitlines()[-1] == (
        'dqn_coin_ray.py: Ray is not installed; pip install "torchrl-coin[ray]"'
    )
    assert "Traceback" not in done.stderr
