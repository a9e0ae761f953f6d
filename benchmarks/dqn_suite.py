"""Six-domain DQN benchmark (paper Section 5.2): ``python benchmarks/dqn_suite.py --help``.

The logic lives in :mod:`coinbench.suite` (also ``torchrl-coin bench``).
"""

import sys

from coinbench.suite import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
