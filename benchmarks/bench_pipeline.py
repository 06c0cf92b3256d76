"""Benchmark of the frame pipeline: ``python benchmarks/bench_pipeline.py [oslecs bench options]``."""

import sys

from oslecs.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
