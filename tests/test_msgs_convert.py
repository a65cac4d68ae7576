"""numpy <-> message conversion (msgs_util.convert): exact round trips, clear rejections.

"Exact" means bit for bit: the lockstep graph reproduces the offline simulator only
if a vector that crosses DDS comes back as the very same float64 numbers, so every
round trip here goes through CDR serialisation too and is compared byte-wise. The
decoders take a deserialised message or its CDR bytes (the nodes' ``raw=True``
subscriptions, msgs_util.cdr); the ``wire`` fixture runs a test with each.
"""

import math

import numpy as np
import pytest

pytestmark = pytest.mark.ros

from rclpy.serialization import deserialize_message, serialize_message

from msgs_util import convert, diagnostics, topics


def _wire(msg):
    """The message as a subscriber gets it: serialised to CDR and back."""
    return deserialize_message(serialize_message(msg), type(msg))


@pytest.fixture(params=["message", "cdr"])
def wire(request):
    """How a subscriber gets a message: deserialised by rclpy, or as its CDR bytes."""
    return _wire if request.param == "message" else serialize_message


def _same_bits(a, b) -> bool:
    return np.asarray(a, dtype=np.float64).tobytes() == np.asarray(b, dtype=np.float64).tobytes()


def _random_states(rng, count):
    scale = np.array([50.0, 10.0, 0.17, 20.0, 5.0, 0.17])
    xi = rng.uniform(-1.0, 1.0, size=(count, 6)) * scale
    xi[::7] *= 1e-12  # tiny values, near the estimator's steady state
    xi[3] = [-0.0, 0.0, -0.0, 1e-300, -5e-324, 0.0]  # signed zeros and subnormals
    return xi


def test_rigid_state_round_trips_bit_for_bit_through_odometry(wire):
    rng = np.random.default_rng(0)
    for k, xi in enumerate(_random_states(rng, 2000)):
        msg = convert.odometry_msg(xi, 10_000_000 * k)
        ns, back = convert.odometry_state(wire(msg))
        assert ns == 10_000_000 * k
        assert _same_bits(back, xi), f"{xi} -> {back} (diff {back - xi})"
        assert msg.header.frame_id == convert.FRAME_GLIDESLOPE
        assert msg.child_frame_id == convert.FRAME_BODY


@pytest.mark.parametrize("scale", [1e-9, 1e-3, 0.17, 1.0, 3.14])
def test_pitch_quaternion_decodes_to_the_angle_exactly_and_is_a_unit_pitch_rotation(scale):
    # The plain sin/cos quaternion misses the angle by an ulp about one time in five,
    # so this fails without the encoder's search over neighbouring floats.
    rng = np.random.default_rng(1)
    for theta in rng.uniform(-scale, scale, 5000):
        qy, qw = convert.pitch_quaternion(theta)
        assert 2.0 * math.atan2(qy, qw) == theta
        # still a unit quaternion to round-off (a few ulps of 1)
        assert abs(math.hypot(qy, qw) - 1.0) <= 4 * 2.0**-52, (theta, qy, qw)
        assert qw > 0.0


def test_pitch_quaternion_has_the_documented_sign_nose_up_about_plus_y():
    qy, qw = convert.pitch_quaternion(0.2)
    assert qy == pytest.approx(math.sin(0.1), abs=1e-15)
    assert qw == pytest.approx(math.cos(0.1), abs=1e-15)


def test_command_round_trips_bit_for_bit_through_wrench_in_body_axes(wire):
    rng = np.random.default_rng(2)
    for tau in rng.uniform(-200.0, 200.0, size=(500, 2)):
        msg = convert.wrench_msg(tau, 123_450_000)
        assert msg.wrench.force.x == -tau[0]  # thrust along the nose, which is -x
        assert msg.wrench.torque.y == tau[1]  # nose-up pitch moment
        ns, back = convert.wrench_command(wire(msg))
        assert ns == 123_450_000 and _same_bits(back, tau)


@pytest.mark.parametrize(
    ("encode", "decode", "shapes"),
    [
        ("estimate_msg", lambda m: convert.estimate_of(m, 26)[:2], [(26,)]),
        ("nominal_state_msg", lambda m: convert.nominal_state_of(m, 14), [(14,)]),
        ("nominal_input_msg", lambda m: convert.nominal_input_of(m, 2, 26)[:3], [(2,), (26,)]),
        ("plan_msg", lambda m: convert.plan_of(m, 26, 2, 20), [(26,), (20, 2), (21, 26)]),
    ],
)
def test_reduced_states_and_plans_round_trip_bit_for_bit(wire, encode, decode, shapes):
    rng = np.random.default_rng(3)
    for ns in (0, 50_000_000_000, 2**53 - 1):
        blocks = [rng.standard_normal(shape) * 10.0 ** rng.integers(-300, 300) for shape in shapes]
        msg = wire(getattr(convert, encode)(ns, *blocks))
        got_ns, *back = decode(msg)
        assert got_ns == ns
        for want, got in zip(blocks, back, strict=True):
            assert got.shape == want.shape and _same_bits(got, want)


def test_labelled_layout_names_each_block_with_its_rows_and_entries():
    msg = convert.plan_msg(5, np.zeros(3), np.ones((4, 2)), np.ones((5, 3)))
    dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
    assert dims == [("x_bar", 3, 3), ("u_plan", 4, 8), ("x_plan", 5, 15)]
    assert msg.layout.data_offset == 1 and msg.data[0] == 5.0
    assert len(msg.data) == 1 + 3 + 8 + 15


def test_stamps_and_clock_round_trip_exactly():
    for ns in (0, 1, 999_999_999, 1_000_000_000, 1_797_178_426_730_672_694):
        assert convert.stamp_ns(_wire(convert.clock_msg(ns)).clock) == ns
        assert convert.clock_ns(_wire(convert.clock_msg(ns))) == ns
    times = convert.StepTimes(0.01)
    for k in (0, 1, 5000, 10**9):
        assert times.step(times.ns(k)) == k


def test_diagnostics_round_trip_numbers_exactly_and_keep_level_and_name():
    values = {"latency_ms_p99": 0.1 + 0.2, "deadline_misses": 3, "done": True, "mode": "realtime"}
    msg = _wire(
        diagnostics.diagnostics_msg(
            7, [diagnostics.Status("/plant", diagnostics.WARN, "hi", values)]
        )
    )
    ns, (status,) = diagnostics.diagnostics_of(msg)
    assert ns == 7 and status.name == "/plant" and status.level == diagnostics.WARN
    assert status.number("latency_ms_p99") == 0.1 + 0.2
    assert status.values["done"] == "true" and status.number("deadline_misses") == 3.0


@pytest.mark.parametrize("name", topics.ALL_TOPICS)
def test_every_topic_type_resolves_to_a_message_class(name):
    cls = convert.message_class(topics.TOPIC_TYPES[name])
    package, _, type_name = topics.TOPIC_TYPES[name].split("/")
    assert cls.__name__ == type_name and cls.__module__.startswith(package + ".msg")


# ----------------------------------------------------------------- rejections
def _odometry(**changes):
    msg = convert.odometry_msg(np.array([1.0, 2.0, 0.1, 0.0, 0.0, 0.0]), 0)
    for path, value in changes.items():
        obj = msg
        *parents, leaf = path.split("__")
        for part in parents:
            obj = getattr(obj, part)
        setattr(obj, leaf, value)
    return msg


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"pose__pose__position__x": math.nan}, r"pose\.position\.x is not finite"),
        ({"twist__twist__angular__y": math.inf}, r"twist\.angular\.y is not finite"),
        ({"pose__pose__orientation__w": 0.5}, "unit quaternion"),
        ({"pose__pose__orientation__x": 0.1}, "rotation about the pitch axis"),
        ({"header__stamp__nanosec": 1_000_000_000}, "nanosec"),
        ({"header__stamp__sec": -1}, "sec >= 0"),
    ],
)
def test_malformed_odometry_is_rejected_naming_the_field(wire, changes, match):
    with pytest.raises(convert.ConversionError, match=match):
        convert.odometry_state(wire(_odometry(**changes)))


def test_malformed_wrench_is_rejected_naming_the_field(wire):
    msg = convert.wrench_msg([100.0, 5.0], 0)
    msg.wrench.force.y = 1.0
    with pytest.raises(convert.ConversionError, match=r"force\.y must be 0"):
        convert.wrench_command(wire(msg))
    msg = convert.wrench_msg([100.0, 5.0], 0)
    msg.wrench.torque.y = math.nan
    with pytest.raises(convert.ConversionError, match=r"torque\.y is not finite"):
        convert.wrench_command(wire(msg))
    msg.header.frame_id = "map"
    with pytest.raises(convert.ConversionError, match="frame_id must be 'base_link', got 'map'"):
        convert.wrench_command(wire(msg))


def test_malformed_arrays_are_rejected_saying_what_differs(wire):
    good = convert.estimate_msg(10, np.arange(4.0))
    with pytest.raises(convert.ConversionError, match=r"must have 7 entries .* got 6"):
        convert.estimate_of(wire(good), 5)  # the wrong size for this ROM (x_hat, age)
    wrong_label = convert.nominal_state_msg(10, np.arange(4.0))
    with pytest.raises(
        convert.ConversionError, match=r"blocks must be \['x_hat', 'age'\], got \['x_bar'\]"
    ):
        convert.estimate_of(wire(wrong_label), 4)
    no_offset = convert.estimate_msg(10, np.arange(4.0))
    no_offset.layout.data_offset = 0
    with pytest.raises(convert.ConversionError, match="data_offset must be 1"):
        convert.estimate_of(wire(no_offset), 4)
    bad_stamp = convert.estimate_msg(10, np.arange(4.0))
    bad_stamp.data[0] = 10.5
    with pytest.raises(convert.ConversionError, match="stamp in integer ns"):
        convert.estimate_of(wire(bad_stamp), 4)
    nan_data = convert.estimate_msg(10, np.arange(4.0))
    nan_data.data[2] = math.nan
    with pytest.raises(convert.ConversionError, match="non-finite"):
        convert.estimate_of(wire(nan_data), 4)
    bad_stride = convert.plan_msg(0, np.zeros(3), np.ones((4, 2)), np.ones((5, 3)))
    bad_stride.layout.dim[1].size = 8
    with pytest.raises(convert.ConversionError, match="'u_plan' must have size 4 and stride 8"):
        convert.plan_of(wire(bad_stride), 3, 2, 4)
    other = convert.estimate_msg(10, np.arange(4.0), bundle="0123456789ab")
    with pytest.raises(convert.ConversionError, match="is from bundle '0123456789ab'"):
        convert.estimate_of(wire(other), 4, bundle="ba9876543210")
    with pytest.raises(convert.ConversionError, match="expected std_msgs/Float64MultiArray"):
        convert.estimate_of(convert.clock_msg(0), 4)


def test_encoders_refuse_non_finite_vectors_so_no_node_publishes_nan():
    with pytest.raises(convert.ConversionError, match="non-finite"):
        convert.odometry_msg([0.0, math.nan, 0.0, 0.0, 0.0, 0.0], 0)
    with pytest.raises(convert.ConversionError, match="non-finite"):
        convert.wrench_msg([math.inf, 0.0], 0)
    with pytest.raises(convert.ConversionError, match="block 'x_hat' has non-finite"):
        convert.estimate_msg(0, [0.0, math.nan])
    with pytest.raises(convert.ConversionError, match=r"\|dtheta\| < pi"):
        convert.odometry_msg([0.0, 0.0, 4.0, 0.0, 0.0, 0.0], 0)
    with pytest.raises(convert.ConversionError, match="must be a vector of 6"):
        convert.odometry_msg(np.zeros(5), 0)
    with pytest.raises(convert.ConversionError, match="stamp"):
        convert.estimate_msg(-1, [0.0])


def test_off_grid_stamp_and_unknown_type_are_rejected():
    with pytest.raises(convert.ConversionError, match="not a multiple of the step"):
        convert.StepTimes(0.01).step(15_000_000)
    with pytest.raises(convert.ConversionError, match="package/msg/Type"):
        convert.message_class("Odometry")
    with pytest.raises(convert.ConversionError, match="unknown message type"):
        convert.message_class("nav_msgs/msg/NoSuchThing")


def test_raw_encoders_give_the_cdr_of_the_very_message_the_plain_encoders_build():
    # raw=True refills a serialised message (msgs_util.cdr.Template): rclpy must read it
    # back as the message the plain encoder builds, for any frames, layouts and bundles
    rng = np.random.default_rng(4)
    cases = []
    for k, xi in enumerate(_random_states(rng, 300)):
        ns = 10_000_000 * k + 999_999_999 * (k % 3)  # seconds and nanoseconds both move
        frames = ("glideslope", "base_link") if k % 2 else ("map", "b")
        cases.append((convert.odometry_msg, (xi, ns, *frames), {}))
        cases.append((convert.wrench_msg, (xi[:2] * 100.0, ns, frames[1]), {}))
        tag = None if k % 3 == 0 else f"{k:012x}"
        cases.append((convert.estimate_msg, (ns, xi, k % 7), {"bundle": tag}))
        cases.append((convert.nominal_input_msg, (ns, xi[:2], xi, k % 3), {"bundle": tag}))
        cases.append((convert.plan_msg, (ns, xi[:3], rng.standard_normal((4, 2)), xi[:3] + 1), {}))
    for encode, args, kwargs in cases:
        msg = encode(*args, **kwargs)
        raw = encode(*args, **kwargs, raw=True)
        assert isinstance(raw, bytes)
        assert deserialize_message(raw, type(msg)) == msg, (encode.__name__, args)
    with pytest.raises(convert.ConversionError, match="non-finite"):
        convert.wrench_msg([math.nan, 0.0], 0, raw=True)
    with pytest.raises(convert.ConversionError, match="block 'x_hat' has non-finite"):
        convert.estimate_msg(0, [0.0, math.inf], raw=True)
