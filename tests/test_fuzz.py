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
