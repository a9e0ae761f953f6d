"""Table 1 as visit counts on the bridge: ``python benchmarks/table1.py --help``.

The harness is :mod:`coinbench` (next to this file; not installed with the package).
"""

import sys

from coinbench.table1 import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], prog="python benchmarks/table1.py"))
