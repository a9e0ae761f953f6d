"""Figure 2 on the bridge problem: ``python benchmarks/bridge.py --help``.

The harness is :mod:`coinbench` (next to this file; not installed with the package).
"""

import sys

from coinbench.bridge_cli import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], prog="python benchmarks/bridge.py"))
