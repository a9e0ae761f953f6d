"""Table 1 as visit counts on the bridge: ``python benchmarks/table1.py --help``."""

import sys

from coinbench.table1 import main

if __name__ == "__main__":
    main(sys.argv[1:])
