"""Mutation fuzzing of the motion readers (BVH, ASF, AMC) and of ``gkpca.load``: a short
deterministic replay here (inside ``make test``); ``make fuzz`` runs the campaign
(tests/fuzz_campaign.py) and the hypothesis profile ``fuzz`` with many examples.

A mutated file must give a valid result or the package's clean error, never another
exception, within 5 seconds per case.
"""

from __future__ import annotations

import os
from datetime import timedelta
from functools import cache

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzz_mutations import CHECKS, OPERATORS, mutate, seeds

settings.register_profile(
    "fuzz-replay",
    max_examples=40,
    derandomize=True,
    deadline=timedelta(seconds=5),
    suppress_health_check=[HealthCheck.too_slow],
    database=None,
)
settings.register_profile(
    "fuzz",
    max_examples=int(os.environ.get("FUZZ_EXAMPLES", "3000")),
    deadline=timedelta(seconds=5),
    suppress_health_check=[HealthCheck.too_slow],
    database=None,
)
PROFILE = os.environ.get("GKPCA_FUZZ_PROFILE", "fuzz-replay")


@cache
def _seeds() -> dict[str, list[bytes]]:
    return seeds()


ops = st.lists(
    st.tuples(st.integers(0, len(OPERATORS) - 1), st.integers(0, 2**32)), min_size=1, max_size=4
)


@pytest.mark.parametrize("reader", sorted(CHECKS))
@settings(settings.get_profile(PROFILE))
@given(pick=st.integers(0, 3), ops=ops)
def test_mutated_files_give_a_result_or_a_clean_error(reader, pick, ops):
    corpus = _seeds()[reader]
    data = mutate(corpus[pick % len(corpus)], ops)
    assert CHECKS[reader](data) in ("valid", "clean")


@pytest.mark.parametrize("reader", sorted(CHECKS))
def test_every_operator_once_on_every_seed(reader):
    for k, data in enumerate(_seeds()[reader]):
        for op in range(len(OPERATORS)):
            for seed in range(3):
                assert CHECKS[reader](mutate(data, [(op, 1000 * k + seed)])) in ("valid", "clean")
