"""The long fuzz run: N mutated inputs per target (tests/fuzzing.py), findings kept.

    bash run.sh fuzz                        # 100,000 inputs for each target, 2 targets at a time
    .venv/bin/python -m benchmarks.fuzz --examples 2000 --targets bvh scene

Each target runs in its own process. For each it records how many inputs loaded and how many got
each oslecs error, the slowest input and the largest allocation peak (tracemalloc), and every
finding (an exception other than oslecs's, an input over 5 s or over 1 GiB) with the input saved
under ``benchmarks/results/fuzz/`` (and the slowest input) so that it can become a regression test. Results go to
``benchmarks/results/fuzz.json``; the exit status is 1 when there was a finding.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def run_target(target: str, examples: int, seed: int) -> dict:
    sys.path.insert(0, str(ROOT))
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hseed

    from tests.fuzzing import SUFFIX, Finding, check, inputs, warm_up

    outcomes, findings, slow_input = Counter(), [], [b""]
    slowest, peak = 0.0, 0
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"input{SUFFIX[target]}"
        warm_up(target, path)

        @hseed(seed)
        @settings(max_examples=examples, database=None, deadline=None, phases=[Phase.generate],
                  suppress_health_check=list(HealthCheck))
        @given(inputs(target))
        def one(data):
            nonlocal slowest, peak
            try:
                r = check(target, data, path)
            except Finding as e:
                outcomes["finding"] += 1
                saved = RESULTS / "fuzz" / f"{target}-{len(findings)}{SUFFIX[target]}"
                saved.parent.mkdir(parents=True, exist_ok=True)
                saved.write_bytes(data)
                findings.append({"message": str(e)[:400], "input": str(saved.relative_to(ROOT))})
                return
            outcomes[r["outcome"]] += 1
            if r["seconds"] > slowest:
                slowest, slow_input[0] = r["seconds"], data
            peak = max(peak, r["peak_bytes"])

        one()
    slow = RESULTS / "fuzz" / f"{target}-slowest{SUFFIX[target]}"
    slow.parent.mkdir(parents=True, exist_ok=True)
    slow.write_bytes(slow_input[0])
    return {"target": target, "inputs": sum(outcomes.values()), "outcomes": dict(outcomes), "findings": findings,
            "slowest_s": round(slowest, 4), "peak_mib": round(peak / 2 ** 20, 1),
            "wall_s": round(time.perf_counter() - start, 1)}


def main(argv=None) -> int:
    sys.path.insert(0, str(ROOT))
    from tests.fuzzing import TARGETS

    p = argparse.ArgumentParser(prog="benchmarks.fuzz", description=__doc__.split("\n\n")[0])
    p.add_argument("--examples", type=int, default=100_000, help="inputs per target (default 100,000)")
    p.add_argument("--targets", nargs="+", default=list(TARGETS), choices=TARGETS)
    p.add_argument("--jobs", type=int, default=2, help="targets run at once (default 2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(RESULTS / "fuzz.json"))
    args = p.parse_args(argv)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_target, t, args.examples, args.seed) for t in args.targets]
        results = [f.result() for f in futures]
    for r in results:
        print(f"{r['target']:8s} {r['inputs']:7d} inputs in {r['wall_s']:7.1f} s: "
              + ", ".join(f"{k} {v}" for k, v in sorted(r["outcomes"].items()))
              + f"; slowest {r['slowest_s'] * 1e3:.0f} ms, peak {r['peak_mib']} MiB, {len(r['findings'])} findings")
        for f in r["findings"][:5]:
            print(f"    {f['message']} ({f['input']})")
    report = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
              "examples": args.examples, "seed": args.seed, "results": results}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(args.out).with_suffix(".json.tmp")
    tmp.write_text(json.dumps(report, indent=1))
    os.replace(tmp, args.out)
    print(f"wrote {args.out}")
    return 1 if any(r["findings"] for r in results) else 0


if __name__ == "__main__":
    raise SystemExit(main())
