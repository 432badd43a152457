"""Tests of the error types, their exit codes and the one-line message (errors.py)."""

import signal

import pytest

from flexlink_msgs_py import errors
from flexlink_msgs_py.errors import (
    EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, FlexlinkError, InputError, one_line,
    OutputError)


def test_the_exit_codes_are_the_documented_ones():
    assert (EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED) == (0, 1, 2, 130)


@pytest.mark.parametrize('kind', [FlexlinkError, InputError, OutputError])
def test_every_expected_failure_exits_2_and_input_is_a_value_error(kind):
    assert kind('x').exit_code == EXIT_BAD_INPUT
    assert issubclass(kind, FlexlinkError)
    assert issubclass(kind, ValueError) is (kind is not FlexlinkError)


def test_one_line_collapses_whitespace_and_shortens_long_decimals():
    error = InputError('value\n   0.12345678901234567 refused:\tmust be\n\n< 1e-3 (not '
                       '1.5 or -2.000000000000001e-05)')
    assert one_line(error) == ('value 0.123457 refused: must be < 1e-3 (not 1.5 or -2e-05)')


def test_one_line_keeps_a_bounded_length_and_names_a_silent_error():
    text = one_line(InputError('a' * 1000), limit=20)
    assert text == 'a' * 17 + '...' and len(text) == 20
    assert one_line(OutputError('')) == 'OutputError'
    assert one_line(KeyError()) == 'KeyError'


def test_an_interruption_is_recorded_in_order(monkeypatch):
    monkeypatch.setattr(errors, '_INTERRUPTS', [])
    assert not errors.interrupted()
    errors.note_interrupt(signal.SIGTERM)
    errors.note_interrupt(signal.SIGINT)
    assert errors.interrupted()
    assert errors._INTERRUPTS == [signal.SIGTERM, signal.SIGINT]
