"""The declarative constraints behind every public value: what each accepts, and its message."""

from __future__ import annotations

import pytest

from snn_cl._validation import Check, Interval, IntList, NoneOr, Options, check_value


@pytest.mark.parametrize(
    "constraint,good,bad,message",
    [
        (
            Interval(float, 0.0, 1.0),
            [0, 0.5, 1.0],
            [-0.1, 1.5, float("nan"), float("inf"), True, "0.5", None],
            "expected a finite number in [0.0, 1.0]",
        ),
        (Interval(float, 0.0, None, closed="neither"), [1e-9, 3], [0, -1.0], "expected a finite number > 0.0"),
        (Interval(int, 1, None), [1, 7], [0, 1.0, True, "2"], "expected an integer >= 1"),
        (Options(("step", "label")), ["step", "label"], ["Step", 1, None], "expected one of 'step', 'label'"),
        (Options((True, False)), [True, False], [1, 0, "true"], "expected one of True, False"),
        (NoneOr(Interval(int, 1, None)), [None, 3], [0, "x"], "expected null or an integer >= 1"),
        (IntList(0), [[0, 1], (5,)], [[], [-1], [1.5], "12", 3], "expected a non-empty list of integers >= 0"),
        (Check(lambda v: v % 2 == 0, "an even number"), [2, 4], [3, "a"], "expected an even number"),
    ],
)
def test_constraints_accept_and_refuse_with_a_message_that_says_what_was_expected(constraint, good, bad, message):
    for value in good:
        check_value("key", value, constraint)
    for value in bad:
        with pytest.raises(ValueError) as info:
            check_value("key", value, constraint)
        assert str(info.value) == f"key: {message}, got {value!r}"
