"""A bag's topics: their connections, message types and counts, and the lookup of the topic of a
kind (LiDAR, IMU, odometry, ...) that a command reads."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from typing import NamedTuple

from datasets.errors import TopicError
from datasets.messages import KIND_OF

KINDS = ("lidar", "imu", "odom", "scan", "pose", "fix")

# LiDAR drivers' own message types, which carry the sweeps but are not PointCloud2: what each is and
# what gives the PointCloud2 the commands read.
_LIVOX = "Livox's own point format (its driver publishes PointCloud2 with xfer_format 0)"
DRIVER_LIDAR_TYPES = {
    "livox_ros_driver/msg/CustomMsg": _LIVOX,
    "livox_ros_driver2/msg/CustomMsg": _LIVOX,
    "velodyne_msgs/msg/VelodyneScan": "Velodyne's raw packets (velodyne_pointcloud turns them into PointCloud2)",
    "ouster_ros/msg/PacketMsg": "Ouster's raw packets (ouster-ros' os_cloud turns them into PointCloud2)",
    "ouster_sensor_msgs/msg/PacketMsg": "Ouster's raw packets (ouster-ros' os_cloud turns them into PointCloud2)",
    "pandar_msgs/msg/PandarScan": "Hesai's raw packets (its driver publishes PointCloud2 from them)",
    "hesai_ros_driver/msg/UdpFrame": "Hesai's raw packets (its driver publishes PointCloud2 from them)",
    "rslidar_msg/msg/RslidarPacket": "RoboSense's raw packets (rslidar_sdk publishes PointCloud2 from them)",
}


class TopicInfo(NamedTuple):
    """One topic of a bag: name and message type spelled as in the bag, message count."""

    name: str
    msgtype: str
    count: int


def ros1_spelling(msgtype: str) -> str:
    """rosbags names every type pkg/msg/Name; a ROS 1 bag spells it pkg/Name."""
    pkg, _, name = msgtype.rpartition("/msg/")
    return f"{pkg}/{name}" if pkg else msgtype


class BagTopics:
    """The topics of the rosbags `connections` of the bag named `bag_name` (in error messages).

    topics : {name: TopicInfo}, sorted by name.  msgtype : {name: type spelled pkg/msg/Name}.
    """

    def __init__(self, connections: Iterable, ros1: bool, bag_name: str):
        self.bag_name = bag_name
        self.connections: dict[str, list] = defaultdict(list)
        for conn in connections:
            self.connections[conn.topic].append(conn)
        self.msgtype = {topic: conns[0].msgtype for topic, conns in self.connections.items()}
        self.topics: dict[str, TopicInfo] = {}
        for topic, conns in sorted(self.connections.items()):
            msgtype = ros1_spelling(conns[0].msgtype) if ros1 else conns[0].msgtype
            self.topics[topic] = TopicInfo(topic, msgtype, sum(c.msgcount for c in conns))

    def kind_of(self, topic: str) -> str | None:
        """'lidar', 'imu', 'odom', 'scan', 'pose', 'fix', 'tf' or None for the topic's message type."""
        return KIND_OF.get(self.msgtype.get(topic, ""))

    def of_kind(self, kind: str) -> list[str]:
        """The topics of `kind` that hold messages."""
        return [name for name, info in self.topics.items() if self.kind_of(name) == kind and info.count > 0]

    def empty_of(self, kind: str) -> list[str]:
        """The topics of `kind` recorded without a message (a driver that never published)."""
        return [name for name, info in self.topics.items() if self.kind_of(name) == kind and info.count == 0]

    def unread_lidar(self) -> list[str]:
        """One line per topic of a LiDAR driver's own message type, which is not read."""
        return [f"{name} carries {info.msgtype}, {DRIVER_LIDAR_TYPES[self.msgtype[name]]}, which is not read"
                for name, info in self.topics.items() if self.msgtype[name] in DRIVER_LIDAR_TYPES and info.count > 0]

    def find(self, kind: str, requested: str | None = None) -> str | None:
        """The topic of `kind` to use: `requested` (checked), the only candidate, or None when none.

        Raises TopicError when `requested` is missing or of another kind, or several candidates exist.
        """
        if kind not in KINDS:
            raise TopicError(f"unknown topic kind '{kind}' (known: {', '.join(KINDS)})")
        if requested is not None:
            if requested not in self.topics:
                raise self._missing(requested)
            if self.kind_of(requested) != kind:
                raise TopicError(f"topic {requested} carries {self.topics[requested].msgtype}, not {kind} data")
            return requested
        candidates = self.of_kind(kind)
        if len(candidates) > 1:
            raise TopicError(f"several {kind} topics in {self.bag_name}: {', '.join(candidates)}; "
                             f"choose one (--{kind}-topic)")
        return candidates[0] if candidates else None

    def selected(self, topics: Iterable[str] | str) -> list:
        """The connections of `topics` (a name or several), each topic once; a missing one is refused."""
        names = [topics] if isinstance(topics, str) else list(topics)
        missing = [t for t in names if t not in self.topics]
        if missing:
            raise self._missing(missing[0])
        return [c for t in dict.fromkeys(names) for c in self.connections[t]]

    def _missing(self, topic: str) -> TopicError:
        return TopicError(f"topic {topic} not in {self.bag_name} (topics: {', '.join(self.topics) or 'none'})")
