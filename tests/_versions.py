"""Version gates of the test suite: behaviour that the oldest supported releases lack."""

import pytest
import tensordict
from packaging.version import Version

#: tensordict 0.14 cannot move a built loss's ``TensorDictParams`` to tensors of another
#: kind (another device, or new tensors on conversion): ``Module.to`` fails in ``set_data``.
#: Build the network on the learner's device before the loss (the recipe does).
NEEDS_TENSORDICT_015 = pytest.mark.skipif(
    Version(tensordict.__version__) < Version("0.15"),
    reason="tensordict < 0.15 cannot move a loss's TensorDictParams to new tensors with .to()",
)
