import numpy as np
import pytest

from lcgym.core.templates import (
    NEGATIVE,
    POSITIVE,
    Fragment,
    Style,
    assemble,
    degree_bucket,
    lower_first,
)


@pytest.mark.parametrize(
    ("magnitude", "bucket"),
    [(0.0, 0), (0.0099, 0), (-0.005, 0), (0.01, 1), (0.0299, 1), (-0.02, 1), (0.03, 2), (0.5, 2)],
)
def test_degree_buckets_at_the_thresholds(magnitude, bucket):
    assert degree_bucket(magnitude) == bucket


FRAGMENTS = [
    Fragment("T", "You should fetch the lid."),
    Fragment("A", "the action is good for the state.", "positive"),
    Fragment("M", "You should close the gripper.", "negative"),
]


def test_assemble_grammar_T_C_A_C_M():
    text = assemble(FRAGMENTS, np.random.default_rng(0))
    t, rest = text.split(". ", 1)
    assert t == "You should fetch the lid"
    connective_a, rest = rest.split(", ", 1)
    assert connective_a in POSITIVE
    a, rest = rest.split(". ", 1)
    assert a == "the action is good for the state"
    connective_m, m = rest.split(", ", 1)
    assert connective_m in NEGATIVE
    assert m == "you should close the gripper."


def test_assemble_is_a_function_of_the_generator():
    texts = {assemble(FRAGMENTS, np.random.default_rng(7)) for _ in range(3)}
    assert len(texts) == 1
    many = {assemble(FRAGMENTS, np.random.default_rng(s)) for s in range(40)}
    assert len(many) > 1


@pytest.mark.parametrize("components", ["T", "A", "M", "TA", "AM", "TM"])
def test_component_subsets_keep_only_those_components(components):
    text = assemble(FRAGMENTS, np.random.default_rng(0), Style.make(components))
    assert text[0].isupper()
    text = text.lower()
    assert ("fetch the lid" in text) == ("T" in components)
    assert ("the action is good" in text) == ("A" in components)
    assert ("close the gripper" in text) == ("M" in components)


def test_verbose_mode_keeps_the_content_and_adds_a_closing():
    text = assemble(FRAGMENTS, np.random.default_rng(3), Style.make("TAM", verbose=True), True)
    for content in ("fetch the lid", "the action is good", "close the gripper"):
        assert content in text
    assert text.endswith(("!", "."))
    assert len(text) > len(assemble(FRAGMENTS, np.random.default_rng(3)))


def test_bad_component_subset_is_rejected():
    with pytest.raises(ValueError, match="subset of 'TAM'"):
        Style.make("TX")
    with pytest.raises(ValueError, match="non-empty"):
        Style.make("")


def test_lower_first():
    assert lower_first("Close the gripper.") == "close the gripper."
    assert lower_first("") == ""
