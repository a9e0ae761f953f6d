import os
import sys
import warnings
from pathlib import Path

import pytest
import torch

os.environ.setdefault("RL_WARNINGS", "False")
warnings.filterwarnings("ignore", category=FutureWarning)
torch.set_num_threads(1)

# the benchmark harness (``benchmarks/coinbench``) is not installed: tests import it from here
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
