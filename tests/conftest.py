"""Hypothesis profiles: 'bounded' in `make test` (about a minute on one core), 'fuzz' for a release
(`make fuzz`); REACHNAV_HYPOTHESIS_PROFILE picks one."""

import os

from hypothesis import HealthCheck, settings

_COMMON = {
    "deadline": None,  # the first examples import and compile; time is bounded by the counts
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    "derandomize": False,
}
settings.register_profile("bounded", max_examples=400, **_COMMON)
settings.register_profile("fuzz", max_examples=10_000, **_COMMON)
settings.load_profile(os.environ.get("REACHNAV_HYPOTHESIS_PROFILE", "bounded"))
