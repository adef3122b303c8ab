"""The shared throttle words: WOT is the full pedal, POT the study's 50 % (part-open throttle
runs of the reference study); numbers and percentages as written; anything else refused."""

from __future__ import annotations

import pytest

from torsion.vocabulary import throttle_fraction


@pytest.mark.parametrize(
    ("text", "fraction"), [("wot", 1.0), ("POT", 0.5), ("50%", 0.5), ("0.3", 0.3), (0.75, 0.75)]
)
def test_throttle_words_and_numbers(text, fraction):
    assert throttle_fraction(text) == pytest.approx(fraction)


@pytest.mark.parametrize("text", ["abc", "1.5", -0.1, "150%"])
def test_anything_else_is_refused(text):
    with pytest.raises(ValueError, match="expected 'wot', 'pot' or a number 0-1"):
        throttle_fraction(text)
