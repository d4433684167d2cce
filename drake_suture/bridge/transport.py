"""ROS 2 topics over Eclipse Cyclone DDS, without a ROS install.

A ROS 2 topic ``/MTMR/body/servo_cf`` is the DDS topic ``rt/MTMR/body/servo_cf`` (the ``rt``
prefix of ROS 2's topic-name mapping), of the message's DDS type
(:mod:`drake_suture.bridge.messages`), with the QoS a ROS 2 node's publishers and
subscriptions get by default (``rmw_qos_profile_default``: reliable, volatile, keep the last
10). A :class:`Node` is one DDS participant in a domain (ROS 2's ``ROS_DOMAIN_ID``) with its
writers and readers.

Cyclone DDS reads its configuration from ``CYCLONEDDS_URI`` when the participant is created.
Unset, the bridge uses :data:`LOOPBACK_CONFIG` (this machine only: the loopback interface,
no multicast, unicast discovery on localhost), which is what the tests and a local client use;
a dVRK on the network needs ``CYCLONEDDS_URI`` set to a configuration of that network
(docs/bridge.md).
"""

from __future__ import annotations

import os
from pathlib import Path

#: The Cyclone DDS configuration used when ``CYCLONEDDS_URI`` is not set.
LOOPBACK_CONFIG = Path(__file__).with_name("cyclonedds_loopback.xml")
#: ROS 2's topic prefix for a topic's DDS name.
TOPIC_PREFIX = "rt"
#: ROS 2's default history depth (``rmw_qos_profile_default``).
HISTORY_DEPTH = 10
#: The domain ids a ROS 2 node can use on Linux (``ROS_DOMAIN_ID``, 0-101 and 215-232;
#: the others collide with the ephemeral port range).
DOMAIN_IDS = (0, 232)


def require() -> None:
    """Raises ValueError (with the install line) unless the ``ros2`` extra is installed."""
    try:
        import cyclonedds  # noqa: F401
    except ImportError as err:
        raise ValueError(f"the bridge needs the ros2 extra ({err.name} is not installed): "
                         "pip install 'drake_suture[ros2]'") from None


def check_domain_id(value) -> int:
    """A DDS domain id as ROS 2 uses them: an integer in [0, 232]. Raises ValueError."""
    if isinstance(value, bool) or not isinstance(value, int) or not DOMAIN_IDS[0] <= value <= DOMAIN_IDS[1]:
        raise ValueError(f"--domain-id must be an integer in [{DOMAIN_IDS[0]}, {DOMAIN_IDS[1]}] (ROS_DOMAIN_ID); "
                         f"got {value!r}")
    return value


def dds_topic(ros_name: str) -> str:
    """The DDS topic name of the ROS 2 topic ``ros_name`` (absolute, e.g. ``/PSM1/measured_js``)."""
    if not ros_name.startswith("/") or "//" in ros_name or ros_name.endswith("/"):
        raise ValueError(f"a ROS 2 topic name must be absolute, e.g. /PSM1/measured_js; got {ros_name!r}")
    return TOPIC_PREFIX + ros_name


def qos():
    """ROS 2's default QoS: reliable, volatile, keep last :data:`HISTORY_DEPTH`."""
    from cyclonedds.core import Policy
    from cyclonedds.qos import Qos
    from cyclonedds.util import duration

    return Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.Durability.Volatile,
               Policy.History.KeepLast(HISTORY_DEPTH))


class Node:
    """One DDS participant in ``domain_id`` with its writers and readers, by ROS 2 topic name.

    ``writer(name, type)`` and ``reader(name, type)`` make (once per name) a DataWriter /
    DataReader of that topic; :meth:`write` sends a sample, :meth:`take` returns the samples
    received since the last take (oldest first, at most :data:`HISTORY_DEPTH` per topic, as a
    ROS 2 subscription's queue keeps). :meth:`close` deletes the participant and all of them."""

    def __init__(self, domain_id: int = 0):
        require()
        if "CYCLONEDDS_URI" not in os.environ:
            os.environ["CYCLONEDDS_URI"] = LOOPBACK_CONFIG.as_uri()
        from cyclonedds.domain import DomainParticipant

        self._qos = qos()
        self._participant = DomainParticipant(check_domain_id(domain_id))
        self._topics, self._writers, self._readers = {}, {}, {}

    def _topic(self, name: str, kind):
        from cyclonedds.topic import Topic

        if name not in self._topics:
            self._topics[name] = Topic(self._participant, dds_topic(name), kind, qos=self._qos)
        topic = self._topics[name]
        if topic.data_type is not kind:
            raise ValueError(f"topic {name} has the type {topic.data_type.__name__}, not {kind.__name__}")
        return topic

    def writer(self, name: str, kind):
        from cyclonedds.pub import DataWriter

        if name not in self._writers:
            self._writers[name] = DataWriter(self._participant, self._topic(name, kind), qos=self._qos)
        return self._writers[name]

    def reader(self, name: str, kind):
        from cyclonedds.sub import DataReader

        if name not in self._readers:
            self._readers[name] = DataReader(self._participant, self._topic(name, kind), qos=self._qos)
        return self._readers[name]

    def write(self, name: str, sample) -> None:
        self.writer(name, type(sample)).write(sample)

    def take(self, name: str) -> list:
        """The samples of topic ``name`` (its reader made before) received since the last take."""
        return [s for s in self._readers[name].take(N=HISTORY_DEPTH) if not isinstance(s, _InvalidSample)]

    def matched(self, name: str) -> int:
        """How many remote readers (of a writer's topic) or writers (of a reader's) are matched."""
        if name in self._writers:
            return len(self._writers[name].get_matched_subscriptions())
        return len(self._readers[name].get_matched_publications())

    def close(self) -> None:
        participant, self._participant = self._participant, None
        self._topics, self._writers, self._readers = {}, {}, {}
        if participant is not None:
            del participant


try:  # (a disposed instance's sample carries no data: it is not a message)
    from cyclonedds.internal import InvalidSample as _InvalidSample
except ImportError:  # the ros2 extra is not installed: Node refuses to start anyway
    class _InvalidSample:  # noqa: D101
        pass


__all__ = ["DOMAIN_IDS", "HISTORY_DEPTH", "LOOPBACK_CONFIG", "Node", "TOPIC_PREFIX", "check_domain_id", "dds_topic",
           "qos", "require"]
