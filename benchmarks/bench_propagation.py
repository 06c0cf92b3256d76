"""Post-effect partial propagation against full FK: ``python benchmarks/bench_propagation.py [options]``."""

import sys

from oslecs.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "--propagation", *sys.argv[1:]]))
