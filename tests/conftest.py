import os
import warnings

import pytest
import torch

os.environ.setdefault("RL_WARNINGS", "False")
warnings.filterwarnings("ignore", category=FutureWarning)
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
