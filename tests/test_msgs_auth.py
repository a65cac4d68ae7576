"""Per-run message authentication (msgs_util.auth): what passes, what does not, and that
every standard reader still sees the standard message."""

import os
import stat

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from msgs_util import convert
from msgs_util.auth import (
    MAGIC,
    TRAILER_BYTES,
    KeyFileError,
    MessageAuth,
    load_key,
    write_key,
)
from msgs_util.convert import UNAUTHENTICATED, ConversionError


@pytest.fixture
def auth(tmp_path):
    return MessageAuth.from_file(write_key(tmp_path / "run.key"))


def _reason(fn, *args):
    with pytest.raises(ConversionError) as info:
        fn(*args)
    return info.value.reason


def test_a_key_file_is_new_owner_only_and_refused_when_others_can_read_it(tmp_path):
    path = write_key(tmp_path / "run.key")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert len(load_key(path)) == 32
    with pytest.raises(FileExistsError):  # never overwritten, never reused
        write_key(path)
    os.chmod(path, 0o640)
    with pytest.raises(KeyFileError, match="can be read by others"):
        load_key(path)
    bad = tmp_path / "short.key"
    bad.write_text("abcd\n")
    os.chmod(bad, 0o600)
    with pytest.raises(KeyFileError, match="64 hex digits"):
        load_key(bad)
    with pytest.raises(KeyFileError, match="cannot read"):
        load_key(tmp_path / "missing.key")


def test_signed_messages_pass_and_stay_standard_messages_for_every_reader(auth):
    xi = np.array([1.0, -2.0, 0.03, 4.0, -0.5, 0.01])
    raw = convert.odometry_msg(xi, 123_000_000, raw=True)
    signed = auth.sign("/measurement", raw)
    assert len(signed) % 4 == 0 and signed[-TRAILER_BYTES:-16] == MAGIC
    assert auth.verify("/measurement", signed) is signed
    # our raw decoder and rclpy's deserialiser both read the same message
    ns, got = convert.odometry_state(signed)
    assert ns == 123_000_000 and np.array_equal(got, xi)
    msg = deserialize_message(signed, convert.Odometry)
    assert msg.header.frame_id == "glideslope" and msg.pose.pose.position.x == 1.0
    # a message object serialised by rclpy (the statuses) signs the same way
    from msgs_util.diagnostics import Status, diagnostics_msg, diagnostics_of

    status = diagnostics_msg(7_000_000, [Status(name="/plant", values={"step": 7})])
    signed = auth.sign("/diagnostics", serialize_message(status))
    back = deserialize_message(auth.verify("/diagnostics", signed), type(status))
    assert diagnostics_of(back)[1][0].values["step"] == "7"


def test_forged_altered_replayed_elsewhere_or_foreign_key_messages_are_unauthenticated(
    auth, tmp_path
):
    raw = convert.wrench_msg([120.0, 5.0], 10_000_000, raw=True)
    signed = auth.sign("/command", raw)
    # no trailer at all: what anyone on the domain sends
    assert _reason(auth.verify, "/command", raw) == UNAUTHENTICATED
    # one bit of the content changed (the thrust), the tag kept
    altered = bytearray(signed)
    altered[-TRAILER_BYTES - 8] ^= 0x01
    assert _reason(auth.verify, "/command", bytes(altered)) == UNAUTHENTICATED
    # the same genuine bytes on another topic, or another vehicle's namespace
    assert _reason(auth.verify, "/applied_command", signed) == UNAUTHENTICATED
    assert _reason(auth.verify, "/uav2/command", signed) == UNAUTHENTICATED
    # signed with another run's key
    other = MessageAuth.from_file(write_key(tmp_path / "other.key"))
    assert _reason(auth.verify, "/command", other.sign("/command", raw)) == UNAUTHENTICATED
    # a trailer with a guessed tag, and bytes too short to hold one
    forged = raw + bytes(-len(raw) % 4) + MAGIC + bytes(16)
    assert _reason(auth.verify, "/command", forged) == UNAUTHENTICATED
    assert _reason(auth.verify, "/command", MAGIC + bytes(16)) == UNAUTHENTICATED
    assert auth.authentic("/command", signed) and not auth.authentic("/command", forged)
