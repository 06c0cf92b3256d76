"""The benchmark harness (``oslecs bench``: :mod:`benchmarks.harness`, its workloads, references,
machine readings and report) and the benchmark scripts; in the source checkout, not installed."""
