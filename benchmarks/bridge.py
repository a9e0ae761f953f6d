"""Figure 2 on the bridge problem: ``python benchmarks/bridge.py --help`` (same as ``torchrl-coin bridge``)."""

import sys

from coinbench.bridge import main

if __name__ == "__main__":
    main(sys.argv[1:])
    sys.exit(0)
