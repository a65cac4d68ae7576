"""colcon test of uav_rompc: a bag written by BagWriter reads back through read_bag, the
one recording reader, and an unfinished bag is refused."""

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from msgs_util import convert
from uav_rompc.mcap_bag import BagError, BagWriter, read_bag


def test_a_written_bag_reads_back_byte_for_byte_and_decoded(tmp_path):
    bag_dir = tmp_path / "bag"
    data = [
        serialize_message(convert.wrench_msg(np.array([100.0 + k, 1.0]), k * 10**7))
        for k in range(5)
    ]
    with BagWriter(bag_dir) as bag:
        bag.add_topic("/command", "geometry_msgs/msg/WrenchStamped")
        for k, raw in enumerate(data):
            bag.write("/command", raw, log_time=k * 10**7, sequence=k + 1)
    rec = read_bag(bag_dir)
    assert [m.data for m in rec["/command"]] == data
    assert [m.sequence for m in rec["/command"]] == [1, 2, 3, 4, 5]
    decoded = rec["/command"][3].message  # by mcap_ros2, from the definition in the bag
    assert decoded.header.stamp.nanosec == 30_000_000 and decoded.wrench.torque.y == 1.0
    raw_only = read_bag(bag_dir, decode=False)
    assert raw_only["/command"][3].message is None
    assert convert.wrench_command(raw_only["/command"][3].data)[1][0] == 103.0


def test_an_unfinished_bag_is_refused(tmp_path):
    bag = BagWriter(tmp_path / "open")
    bag.add_topic("/command", "geometry_msgs/msg/WrenchStamped")
    bag.write("/command", serialize_message(convert.wrench_msg(np.zeros(2), 0)), log_time=0)
    bag.flush_if_due()
    with pytest.raises(BagError):
        read_bag(tmp_path / "open")
