"""A short, deterministic slice of the fuzz suite (tests/fuzzing.py): every loader and the scene
parser, mutated inputs, only oslecs's own errors, in time, within memory. The long run is
``bash run.sh fuzz`` (benchmarks/fuzz.py); the inputs it found are kept below as regressions."""

import pytest
from hypothesis import HealthCheck, Phase, given, settings

from tests.fuzzing import SUFFIX, TARGETS, check, inputs

EXAMPLES = 150


@pytest.mark.parametrize("target", TARGETS)
def test_mutated_inputs_get_an_oslecs_error_or_load(tmp_path, target):
    path = tmp_path / f"input{SUFFIX[target]}"

    @settings(max_examples=EXAMPLES, derandomize=True, database=None, deadline=None,
              phases=[Phase.generate, Phase.shrink], suppress_health_check=list(HealthCheck))
    @given(inputs(target))
    def run(data):
        check(target, data, path)

    run()


# Inputs the fuzz runs found, each once an internal error (kept as found, minimised by hypothesis).
FOUND = [
    ("scene", b'"models" = {"p" = {"path" = true}}\n"crowd" = [{"model" = "p", "count" = 2, "clip" = "walk"}]\n'
              b'"output" = {"path" = "out.mp4", "resolution" = [1000000000000, 48], "duration" = 1e+308}\n'),
]


@pytest.mark.parametrize("target, data", FOUND)
def test_found_inputs_stay_fixed(tmp_path, target, data):
    assert check(target, data, tmp_path / f"input{SUFFIX[target]}")["outcome"] != "ok"
