"""The rule for saying a repeating fault again (unreadable mocap datagrams)."""

from coop_fc.adapters.link import REPORT_EVERY, report_due


def test_the_first_fault_is_said_at_once() -> None:
    assert report_due(1, 0)
    assert report_due(7, 0)  # several arrived before the loop looked: still said
    assert not report_due(0, 0)


def test_then_once_per_report_every_more() -> None:
    assert not report_due(REPORT_EVERY, 1)  # 99 more since the first
    assert report_due(REPORT_EVERY + 1, 1)
    assert not report_due(1, 1)


def test_a_jump_past_a_multiple_is_not_missed() -> None:
    # Said at 1; the count then goes 99 → 101 between two looks: no multiple of 100 is seen, but
    # 100 more have come since the last report, so it is said.
    assert not report_due(99, 1)
    assert report_due(101, 1)
    assert report_due(1050, 101)
