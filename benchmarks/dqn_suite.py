"""Six-domain DQN benchmark (paper Section 5.2): ``python benchmarks/dqn_suite.py --help``.

The harness is :mod:`coinbench` (next to this file; not installed with the package).
"""

import sys

from coinbench.suite_cli import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], prog="python benchmarks/dqn_suite.py"))
