"""validation/calibrate.py: the surrogates' cleaning degree is the one whose noise matches the seeds'."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))

from calibrate import choose_l_remove, match_score, parse_l_remove  # noqa: E402


def test_match_score_is_the_median_ratio_beyond_the_first_shell():
    # shell 0-1 (never fitted) and non-finite shells do not count
    assert match_score([40.0, 0.5, 1.0, 2.0, math.nan]) == 1.0
    assert math.isnan(match_score([3.0, math.nan]))


@pytest.mark.parametrize("scores, chosen", [
    ({2: 1.13, 3: 0.59, 4: 0.42}, 2),   # surrogates a little noisier than the seeds with l <= 2 removed
    ({2: 2.2, 3: 0.89, 4: 0.5}, 3),     # much noisier: the l = 3 patterns must go too
    ({2: 0.7, 3: 0.4}, 2),              # too quiet already: the smallest degree tried
    ({2: math.nan, 3: 1.3}, 3),         # a candidate without a score is never chosen
    ({3: 5.0}, 3),                      # one candidate is used as given
])
def test_choose_l_remove_takes_the_ratio_closest_to_one_on_a_log_scale(scores, chosen):
    assert choose_l_remove(scores) == chosen


def test_parse_l_remove():
    assert parse_l_remove("auto") == (2, 3, 4)
    assert parse_l_remove("3") == (3,)
    assert parse_l_remove(2) == (2,)
    assert parse_l_remove("2,3") == (2, 3)
    with pytest.raises(ValueError, match="l-remove"):
        parse_l_remove("0")
