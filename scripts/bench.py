"""Benchmark of the telehaptic loop: ``python scripts/bench.py [options]``.

The same as ``telehaptic bench`` (the code is in telehaptic_mj/benchmarks/bench.py);
``--help`` lists
the options.
"""

import sys

from telehaptic_mj.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
