"""Tests of the design room's error (design/errors.py)."""

import pytest

from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.placement import place_single_input
from flexlink_msgs_py.errors import EXIT_BAD_INPUT, FlexlinkError, InputError, one_line


def test_a_design_error_is_bad_input():
    # the commands turn an InputError into exit 2; a ValueError-catching caller sees it too
    assert issubclass(DesignError, InputError)
    assert issubclass(DesignError, ValueError)
    assert issubclass(DesignError, FlexlinkError)
    assert EXIT_BAD_INPUT == 2


def test_the_design_raises_it_with_a_one_line_reason():
    with pytest.raises(InputError) as info:
        place_single_input([[-1.0, 0.0], [0.0, -2.0]], [1.0, 0.0], [-3.0, -4.0])
    assert type(info.value) is DesignError
    assert 'uncontrollable' in str(info.value)
    assert one_line(info.value) == ' '.join(str(info.value).split())
