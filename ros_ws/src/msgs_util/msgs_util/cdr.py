"""The serialised bytes of the graph's hot-loop messages, read and written without
rclpy message objects.

A subscription made with ``raw=True`` hands its callback the message as DDS carried
it: a 4-byte encapsulation header (``00 01`` little endian, ``00 00`` big endian, then
two option bytes) and the fields in plain CDR (XCDR1, the ROS 2 default), each aligned
to its own size counted from the end of the header. rclpy's own deserialisation builds
a Python object per nested message (an Odometry is 13 of them, about 0.1 ms here;
docs/benchmarks.md, "Loop latency"); the readers below take the few numbers the graph
needs straight from the bytes, the float64 blocks as one ``numpy.frombuffer`` view.

Only the layouts of ``nav_msgs/Odometry``, ``geometry_msgs/WrenchStamped`` and
``std_msgs/Float64MultiArray`` are read; :mod:`msgs_util.convert` validates what they
return exactly as for the deserialised messages (the tests check both paths give the
same result, and rclpy's serialiser as the reference for the byte layout). Anything
that does not parse (too short, another encapsulation, a string without its NUL or
not UTF-8, a length past the end) raises :class:`CdrError` naming what and where.
Trailing bytes after the last field are ignored (serialisers pad to 4 bytes).

Writing: ``Publisher.publish`` takes the CDR bytes as well. Every message a node sends
on one topic has the same bytes but for its stamp and its float64 numbers, so
:class:`Template` keeps one message serialised by rclpy and writes the numbers into a
copy (:mod:`msgs_util.convert`'s encoders with ``raw=True``; the tests check that rclpy
deserialises the result to the very message the plain encoder builds).
"""

from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

_HEADER = 4  # encapsulation id (2 bytes) and options (2 bytes)
_ORDER = {0: ">", 1: "<"}  # encapsulation id 0x0000 CDR_BE, 0x0001 CDR_LE
_U32 = {e: struct.Struct(e + "I") for e in "<>"}
_STAMP = {e: struct.Struct(e + "iI") for e in "<>"}
_F8 = {e: np.dtype(e + "f8") for e in "<>"}

ODOMETRY_DOUBLES = 85  # pose (3 + 4), its covariance (36), twist (3 + 3), its covariance (36)
WRENCH_DOUBLES = 6  # force (3), torque (3)


class CdrError(ValueError):
    """Bytes that are not the CDR of the expected message."""


class Header(NamedTuple):
    """``std_msgs/Header``: ``stamp.sec``, ``stamp.nanosec``, ``frame_id``."""

    sec: int
    nanosec: int
    frame_id: str


class Odometry(NamedTuple):
    """``nav_msgs/Odometry``: the header, ``child_frame_id`` and its 85 float64, in order:
    position (0:3), orientation x y z w (3:7), pose covariance (7:43), twist linear
    (43:46), angular (46:49), twist covariance (49:85)."""

    header: Header
    child_frame_id: str
    values: np.ndarray


class WrenchStamped(NamedTuple):
    """``geometry_msgs/WrenchStamped``: the header and force x y z, torque x y z."""

    header: Header
    values: np.ndarray


class Float64MultiArray(NamedTuple):
    """``std_msgs/Float64MultiArray``: ``layout.dim`` as ``(label, size, stride)``,
    ``layout.data_offset`` and ``data``."""

    dims: tuple[tuple[str, int, int], ...]
    data_offset: int
    data: np.ndarray


class _Reader:
    __slots__ = ("data", "order", "pos")

    def __init__(self, data: bytes, what: str) -> None:
        if len(data) < _HEADER:
            raise CdrError(f"{what}: {len(data)} bytes, shorter than the CDR header")
        if data[0] != 0 or data[1] not in _ORDER:
            raise CdrError(
                f"{what}: encapsulation {bytes(data[:2]).hex()} is not plain CDR "
                "(0000 big endian or 0001 little endian)"
            )
        self.data, self.pos, self.order = data, _HEADER, _ORDER[data[1]]

    def _span(self, size: int, align: int, what: str) -> int:
        start = self.pos + (-(self.pos - _HEADER) % align)
        if start + size > len(self.data):
            raise CdrError(f"{what} at byte {start}: needs {size} bytes, {len(self.data)} in all")
        self.pos = start + size
        return start

    def uint32(self, what: str) -> int:
        return _U32[self.order].unpack_from(self.data, self._span(4, 4, what))[0]

    def string(self, what: str) -> str:
        length = self.uint32(what)
        if length == 0:  # some serialisers write "" without its NUL
            return ""
        start = self._span(length, 1, what)
        raw = self.data[start : start + length]
        if raw[-1] != 0:
            raise CdrError(f"{what} at byte {start} does not end with NUL")
        try:
            return bytes(raw[:-1]).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CdrError(f"{what} at byte {start} is not UTF-8 ({exc.reason})") from None

    def stamp(self, what: str) -> tuple[int, int]:
        return _STAMP[self.order].unpack_from(self.data, self._span(8, 4, what))

    def header(self) -> Header:
        sec, nanosec = self.stamp("header.stamp")
        return Header(sec, nanosec, self.string("header.frame_id"))

    def float64s(self, count: int, what: str) -> np.ndarray:
        start = self._span(8 * count, 8 if count else 1, what)
        return np.frombuffer(self.data, dtype=_F8[self.order], count=count, offset=start)


def read_leading_stamp(data: bytes) -> tuple[int, int]:
    """``(sec, nanosec)`` of a serialised message that begins with a
    ``builtin_interfaces/Time`` (a ``std_msgs/Header`` first, or ``rosgraph_msgs/Clock``)."""
    return _Reader(data, "builtin_interfaces/Time").stamp("stamp")


def read_odometry(data: bytes) -> Odometry:
    """The fields of a serialised ``nav_msgs/Odometry``."""
    r = _Reader(data, "nav_msgs/Odometry")
    header = r.header()
    child = r.string("child_frame_id")
    return Odometry(header, child, r.float64s(ODOMETRY_DOUBLES, "pose and twist"))


def read_wrench_stamped(data: bytes) -> WrenchStamped:
    """The fields of a serialised ``geometry_msgs/WrenchStamped``."""
    r = _Reader(data, "geometry_msgs/WrenchStamped")
    header = r.header()
    return WrenchStamped(header, r.float64s(WRENCH_DOUBLES, "wrench"))


def read_float64_multi_array(data: bytes) -> Float64MultiArray:
    """The fields of a serialised ``std_msgs/Float64MultiArray``.

    Everything before the data (the layout and the data's length) is the same for
    every message of one topic, so the last such prefix is kept per message length: a
    message that starts with it is read with one comparison and one ``frombuffer``.
    """
    memo = _LAYOUTS.get(len(data))
    if memo is not None and data.startswith(memo[0]):
        _, dims, offset, count, order = memo
        return Float64MultiArray(dims, offset, np.frombuffer(data, _F8[order], count, len(memo[0])))
    r = _Reader(data, "std_msgs/Float64MultiArray")
    n_dims = r.uint32("length of layout.dim")
    if n_dims > len(data):  # each dimension takes at least 12 bytes
        raise CdrError(f"layout.dim claims {n_dims} dimensions in {len(data)} bytes")
    dims = []
    for i in range(n_dims):
        try:
            dims.append((r.string("label"), r.uint32("size"), r.uint32("stride")))
        except CdrError as exc:
            raise CdrError(f"layout.dim[{i}].{exc}") from None
    offset = r.uint32("layout.data_offset")
    count = r.uint32("length of data")
    values = r.float64s(count, "data")
    start = r.pos - 8 * count
    if len(_LAYOUTS) >= _MAX_LAYOUTS:
        _LAYOUTS.clear()
    _LAYOUTS[len(data)] = (bytes(data[:start]), tuple(dims), offset, count, r.order)
    return Float64MultiArray(tuple(dims), offset, values)


# message length -> (bytes before the data, dims, data_offset, count, byte order)
_LAYOUTS: dict[int, tuple[bytes, tuple, int, int, str]] = {}
_MAX_LAYOUTS = 64


class Template:
    """A message serialised by rclpy whose last field is a block of float64, refilled.

    ``sample``: little-endian CDR bytes; ``stamp``: whether they begin with a
    ``std_msgs/Header`` (its stamp is rewritten); ``n_values``: the float64 at the end
    that are rewritten (all the others stay as in ``sample``).
    """

    __slots__ = ("_at", "_sample", "_stamp", "n_values")

    def __init__(self, sample: bytes, n_values: int, stamp: bool = True) -> None:
        at = len(sample) - 8 * n_values
        if sample[:2] != b"\x00\x01" or at < _HEADER or (at - _HEADER) % 8:
            raise CdrError(
                f"a template needs little-endian CDR ending in {n_values} aligned float64, "
                f"got {len(sample)} bytes starting {bytes(sample[:2]).hex()}"
            )
        self._sample, self._at, self._stamp, self.n_values = bytes(sample), at, stamp, n_values

    def fill(self, values: np.ndarray, sec: int = 0, nanosec: int = 0) -> bytes:
        """The sample with ``values`` (float64, ``n_values`` of them) and the stamp."""
        block = np.asarray(values, dtype=_F8["<"]).tobytes()
        if len(block) != 8 * self.n_values:
            raise CdrError(f"expected {self.n_values} float64 values, got {len(block) // 8}")
        if not self._stamp:
            return self._sample[: self._at] + block
        buf = bytearray(self._sample[: self._at])
        _STAMP["<"].pack_into(buf, _HEADER, sec, nanosec)
        return bytes(buf) + block
