import numpy as np
import pytest

from lcgym.core.critique import Guidance
from lcgym.tasks.metaworld import BOXCLOSE_SCHEMA, SWEEP_SCHEMA


@pytest.mark.parametrize(
    ("schema", "n_heads", "largest", "stages"),
    [(SWEEP_SCHEMA, 6, 3, 2), (BOXCLOSE_SCHEMA, 6, 3, 3)],
)
def test_head_counts_match_the_paper(schema, n_heads, largest, stages):
    # Paper, Table "Hyperparameters": classifier heads / classes = 6 / 3 for Sweep and BoxClose.
    heads = schema.heads
    assert len(heads) == n_heads
    assert max(len(h.classes) for h in heads) == largest
    assert len(heads[0].classes) == stages
    assert [h.component for h in heads] == ["T", "A", "M", "M", "M", "M"]


def test_codes_and_reward():
    critique = BOXCLOSE_SCHEMA.critique(
        stage=1, optimal=False, guidance=[Guidance("z", 2, 0.05), Guidance("gripper", 2)]
    )
    # heads: stage, optimal, gripper, x, y, z; guidance is put in slot order.
    np.testing.assert_array_equal(critique.codes, [1, 0, 2, 0, 0, 2])
    assert critique.codes.dtype == np.int64
    assert [g.slot for g in critique.guidance] == ["gripper", "z"]
    assert critique.reward == pytest.approx(-1.0 + 0.5)
    good_place = BOXCLOSE_SCHEMA.critique(stage=2, optimal=True)
    assert good_place.reward == pytest.approx(2.0)
    np.testing.assert_array_equal(good_place.codes, [2, 1, 0, 0, 0, 0])


def test_rendered_text_follows_the_structure():
    critique = SWEEP_SCHEMA.critique(
        stage=0, optimal=False, guidance=[Guidance("gripper", 1), Guidance("x", 1, 0.02)]
    ).with_text(np.random.default_rng(0))
    text = critique.text
    assert "the cube" in text.split(". ")[0]
    assert any(
        w in text
        for w in (
            "not good",
            "not right",
            "not helpful",
            "not useful",
            "not working",
            "bad for",
            "wrong for",
        )
    )
    assert "open the gripper" in text or "gripper should be opened" in text
    assert "left" in text and any(d in text for d in ("steadily", "calmly", "gradually"))


def test_invalid_critiques_are_rejected():
    with pytest.raises(ValueError, match="stage 5"):
        SWEEP_SCHEMA.critique(stage=5, optimal=True)
    with pytest.raises(ValueError, match="class 3"):
        SWEEP_SCHEMA.critique(stage=0, optimal=True, guidance=[Guidance("x", 3)])
    with pytest.raises(KeyError, match="no guidance slot"):
        SWEEP_SCHEMA.critique(stage=0, optimal=True, guidance=[Guidance("w", 1)])


@pytest.mark.parametrize("schema", [SWEEP_SCHEMA, BOXCLOSE_SCHEMA])
def test_parse_inverts_render(schema):
    rng = np.random.default_rng(0)
    for _ in range(300):
        stage = int(rng.integers(len(schema.stages)))
        guidance = [
            Guidance(slot.name, int(rng.integers(1, len(slot.classes))), float(rng.uniform(0, 0.1)))
            for slot in schema.slots
            if rng.random() < 0.5
        ]
        critique = schema.critique(stage, bool(rng.random() < 0.5), guidance).with_text(rng)
        np.testing.assert_array_equal(schema.parse(critique.text), critique.codes)
    codes = schema.parse("Something else entirely.")
    assert codes[0] == -1 and codes[1] == -1 and not codes[2:].any()


def test_override_slot_replaces_t_and_m_and_is_not_a_head():
    from lcgym.core.critique import LabelSchema, PhraseSlot, Stage

    stop = PhraseSlot("stop", ("stop",), (("stop now.",),))
    alarm = PhraseSlot("alarm", ("alarm",), (("something broke.",),))
    schema = LabelSchema(
        "toy", (Stage("go", ("Go on.",)),), (stop, alarm), override_slots=("alarm",)
    )
    assert [h.name for h in schema.heads] == ["stage", "optimal", "stop"]
    normal = schema.critique(0, True, [Guidance("stop", 1)]).with_text(np.random.default_rng(0))
    assert normal.text.startswith("Go on.") and normal.text.endswith("stop now.")
    broken = schema.critique(0, False, [Guidance("alarm", 1), Guidance("stop", 1)])
    text = broken.with_text(np.random.default_rng(0)).text
    assert text.startswith("The action is") and text.endswith("something broke.")
    assert "Go on." not in text and "stop now." not in text
    np.testing.assert_array_equal(broken.codes, [0, 0, 1])
    with pytest.raises(ValueError, match="override slots"):
        LabelSchema("toy", (Stage("go", ("Go on.",)),), (stop,), override_slots=("nope",))
