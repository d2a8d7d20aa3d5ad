"""A pytest plugin that registers the hypothesis profile ``mutation`` (loaded with
``-p mutation_profile`` before the tests' conftest, which selects it from
``HYPOTHESIS_PROFILE``).

Fixed examples (derandomised), 15 per test, no shrinking and no example database: a
mutant that fails a property fails it on its first bad example, and is not kept busy
shrinking it, and no mutant replays another mutant's failures.
"""

from hypothesis import HealthCheck, Phase, settings

settings.register_profile(
    "mutation",
    derandomize=True,
    deadline=None,
    max_examples=15,
    database=None,
    phases=[Phase.explicit, Phase.generate],
    suppress_health_check=[HealthCheck.too_slow],
)
