"""colcon test of msgs_util: the message encoders and decoders, message and CDR bytes."""

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from msgs_util import convert

XI = np.array([1.5, -0.25, np.radians(3.0), 0.5, -0.1, np.radians(-2.0)])


def test_an_odometry_decodes_to_the_state_it_encodes_from_the_message_and_the_bytes():
    msg = convert.odometry_msg(XI, 123_450_000)
    for form in (msg, serialize_message(msg), convert.odometry_msg(XI, 123_450_000, raw=True)):
        ns, xi = convert.odometry_state(form)
        assert ns == 123_450_000
        np.testing.assert_allclose(xi, XI, rtol=0, atol=1e-15)


def test_a_wrench_round_trips_and_a_non_finite_command_is_refused():
    ns, tau = convert.wrench_command(convert.wrench_msg(np.array([120.0, 5.0]), 10_000_000))
    assert ns == 10_000_000
    np.testing.assert_array_equal(tau, [120.0, 5.0])
    with pytest.raises(convert.ConversionError):
        convert.wrench_msg(np.array([np.nan, 0.0]), 0)


def test_bytes_cut_short_are_a_conversion_error_not_a_crash():
    data = serialize_message(convert.odometry_msg(XI, 0))
    with pytest.raises(convert.ConversionError):
        convert.odometry_state(data[:-9])
