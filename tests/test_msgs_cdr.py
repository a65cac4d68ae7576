"""msgs_util.cdr: the CDR bytes of Odometry, WrenchStamped and Float64MultiArray, read
without rclpy objects (the nodes' raw subscriptions).

Two references for the byte layout: rclpy's own serialiser (what DDS carries between our
nodes) and mcap_ros2's independent CDR writer, which can also write big endian. Bytes
that are not such a message (cut short anywhere, another encapsulation, a broken
string) raise CdrError, never anything else.
"""

import io

import numpy as np
import pytest

pytestmark = pytest.mark.ros

from geometry_msgs.msg import WrenchStamped
from mcap_ros2._cdr import CdrWriter, EncapsulationKind
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from msgs_util import cdr, convert


def _random_odometry(rng, frame="glideslope", child="base_link") -> Odometry:
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(rng.integers(0, 2**31)), 123
    msg.header.frame_id, msg.child_frame_id = frame, child
    p, t = msg.pose, msg.twist
    p.pose.position.x, p.pose.position.y, p.pose.position.z = rng.standard_normal(3)
    q = p.pose.orientation
    q.x, q.y, q.z, q.w = rng.standard_normal(4)
    p.covariance = rng.standard_normal(36)
    t.twist.linear.x, t.twist.linear.y, t.twist.linear.z = rng.standard_normal(3)
    t.twist.angular.x, t.twist.angular.y, t.twist.angular.z = rng.standard_normal(3)
    t.covariance = rng.standard_normal(36)
    return msg


def _odometry_values(msg: Odometry) -> list[float]:
    p, t = msg.pose.pose, msg.twist.twist
    return [
        *(p.position.x, p.position.y, p.position.z),
        *(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w),
        *msg.pose.covariance,
        *(t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z),
        *msg.twist.covariance,
    ]


@pytest.mark.parametrize(
    ("frame", "child"), [("glideslope", "base_link"), ("", "b"), ("ä", "abc"), ("x" * 13, "")]
)
def test_odometry_fields_are_read_as_rclpy_wrote_them(frame, child):
    # frame ids of every length modulo 4 and 8 move the float64 block's alignment
    rng = np.random.default_rng(0)
    for _ in range(50):
        msg = _random_odometry(rng, frame, child)
        o = cdr.read_odometry(serialize_message(msg))
        assert o.header == (msg.header.stamp.sec, msg.header.stamp.nanosec, frame)
        assert o.child_frame_id == child
        assert o.values.tolist() == _odometry_values(msg)


def test_wrench_and_arrays_are_read_as_rclpy_wrote_them():
    rng = np.random.default_rng(1)
    w = WrenchStamped()
    w.header.stamp.sec, w.header.stamp.nanosec, w.header.frame_id = 7, 999_999_999, "base_link"
    f, t = w.wrench.force, w.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = rng.standard_normal(6)
    got = cdr.read_wrench_stamped(serialize_message(w))
    assert got.header == (7, 999_999_999, "base_link")
    assert got.values.tolist() == [f.x, f.y, f.z, t.x, t.y, t.z]
    for n_dims, n_data in [(0, 0), (1, 5), (3, 28), (5, 0)]:
        a = Float64MultiArray()
        a.layout.dim = [
            MultiArrayDimension(label="d" * i, size=i + 1, stride=2 * i) for i in range(n_dims)
        ]
        a.layout.data_offset = 3
        a.data = rng.standard_normal(n_data).tolist()
        got = cdr.read_float64_multi_array(serialize_message(a))
        assert got.dims == tuple((d.label, d.size, d.stride) for d in a.layout.dim)
        assert got.data_offset == 3 and got.data.tolist() == list(a.data)


def _wrench_cdr(kind, sec, nanosec, frame, values) -> bytes:
    buf = io.BytesIO()
    w = CdrWriter(buf, kind)
    w.write_int32(sec)
    w.write_uint32(nanosec)
    w.write_string(frame)
    for v in values:
        w.write_float64(v)
    return buf.getvalue()


def test_an_independent_writer_little_and_big_endian_reads_back_the_same_command():
    # mcap_ros2's CdrWriter: its little-endian bytes are rclpy's, byte for byte but for the
    # two alignment bytes after the frame id (bytes 26:28, which rclpy does not clear), and
    # its big-endian bytes (which rclpy never writes) decode to the same command
    tau = [12.5, -3.25]
    msg = convert.wrench_msg(tau, 1_230_000_000)
    values = [-tau[0], 0.0, 0.0, 0.0, tau[1], 0.0]
    le = _wrench_cdr(EncapsulationKind.CDR_LE, 1, 230_000_000, "base_link", values)
    ours = serialize_message(msg)
    assert len(le) == len(ours) and le[:26] == ours[:26] and le[28:] == ours[28:]
    be = _wrench_cdr(EncapsulationKind.CDR_BE, 1, 230_000_000, "base_link", values)
    assert be != le
    for data in (le, be):
        ns, back = convert.wrench_command(data)
        assert ns == 1_230_000_000 and back.tolist() == tau


def test_an_array_whose_layout_changes_at_the_same_length_is_read_anew():
    # the reader keeps the last layout per message length: a message of the same length
    # with another label must not be read with the remembered one
    a = convert.estimate_msg(10, np.arange(4.0), bundle="0123456789ab")
    b = convert.estimate_msg(20, np.arange(4.0) + 1, bundle="ba9876543210")
    ra, rb = serialize_message(a), serialize_message(b)
    assert len(ra) == len(rb)
    for data, tag, first in [
        (ra, "0123456789ab", 10.0),
        (rb, "ba9876543210", 20.0),
        (ra, "0123456789ab", 10.0),
    ]:
        got = cdr.read_float64_multi_array(data)
        assert got.dims[-1][0] == f"bundle={tag}" and got.data[0] == first


@pytest.mark.parametrize(
    ("reader", "msg"),
    [
        (cdr.read_odometry, convert.odometry_msg(np.ones(6) * 0.1, 10)),
        (cdr.read_wrench_stamped, convert.wrench_msg([1.0, 2.0], 10)),
        (cdr.read_float64_multi_array, convert.estimate_msg(10, np.ones(26), bundle="abc")),
    ],
    ids=["odometry", "wrench", "array"],
)
def test_bytes_cut_short_anywhere_raise_cdr_error(reader, msg):
    data = serialize_message(msg)
    reader(data)
    # the encoder pads to 4 bytes: the last whole field ends at most 3 bytes before
    short = [n for n in range(len(data)) if n < len(data) - 3]
    for n in short:
        with pytest.raises(cdr.CdrError):
            reader(data[:n])


def test_bad_encapsulation_and_broken_strings_are_named():
    good = serialize_message(convert.wrench_msg([1.0, 2.0], 10))
    with pytest.raises(cdr.CdrError, match="encapsulation 0003 is not plain CDR"):
        cdr.read_wrench_stamped(b"\x00\x03" + good[2:])  # parameter-list CDR
    # the frame id's length is at bytes 12:16, its text from 16 ("base_link\0", 10 bytes)
    no_nul = good[:25] + b"x" + good[26:]
    with pytest.raises(cdr.CdrError, match="header.frame_id at byte 16 does not end with NUL"):
        cdr.read_wrench_stamped(no_nul)
    not_utf8 = good[:16] + b"\xff" + good[17:]
    with pytest.raises(cdr.CdrError, match="header.frame_id at byte 16 is not UTF-8"):
        cdr.read_wrench_stamped(not_utf8)
    huge = serialize_message(convert.estimate_msg(10, np.ones(3)))
    huge = huge[:4] + (2**31).to_bytes(4, "little") + huge[8:]
    with pytest.raises(cdr.CdrError, match="claims 2147483648 dimensions"):
        cdr.read_float64_multi_array(huge)
    # and through the decoders, a rejection for the nodes to count
    with pytest.raises(convert.ConversionError) as err:
        convert.wrench_command(good[:20])
    assert err.value.reason == convert.MALFORMED


def test_the_leading_stamp_the_recorder_takes_as_publish_time():
    from uav_rompc.mcap_bag import cdr_leading_stamp_ns

    clock = serialize_message(convert.clock_msg(1_797_178_426_730_672_694))
    assert cdr.read_leading_stamp(clock) == (1_797_178_426, 730_672_694)
    be = _wrench_cdr(EncapsulationKind.CDR_BE, 3, 5, "base_link", [0.0] * 6)
    assert cdr_leading_stamp_ns(be) == 3_000_000_005
    assert cdr_leading_stamp_ns(clock[:11]) is None  # cut short
    assert cdr_leading_stamp_ns(b"\x00\x03" + clock[2:]) is None  # parameter-list CDR
