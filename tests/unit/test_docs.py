"""The generated docs match the code."""

from pathlib import Path

from commflock.bus.reference import message_reference

ROOT = Path(__file__).resolve().parents[2]


def test_message_reference_is_current():
    assert (ROOT / "docs" / "messages.md").read_text().strip() == message_reference().strip(), (
        "docs/messages.md is stale: run `python -m commflock.bus.reference > docs/messages.md`")


def test_parameter_reference_is_current():
    from commflock.bus.params_reference import with_reference

    text = (ROOT / "docs" / "scenarios.md").read_text()
    assert text == with_reference(text), (
        "docs/scenarios.md's parameter section is stale: run `python -m commflock.bus.params_reference "
        "docs/scenarios.md`")
