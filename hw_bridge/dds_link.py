"""The DDS side of the bridge: one participant on a chosen interface and domain (thin I/O).

Uses ``cyclonedds`` directly with the interface configuration of the Unitree SDK's
``ChannelFactoryInitialize(domain, interface)`` (``NetworkInterface name=...``), and the SDK's
``unitree_hg`` types, so it talks to a real G1 exactly as the SDK does, while the bridge keeps its
own participant: it can read the DDS discovery data (who writes ``rt/arm_sdk``) and tests can use a
private domain id. Default QoS everywhere, as the SDK uses, so it matches the robot's endpoints.

Setting the interface explicitly matters: with autodetermination cyclonedds may pick an interface
without a route to the robot, or complain "selected interface lo is not multicast-capable".
"""

from __future__ import annotations

from typing import Any

from hw_bridge.errors import DdsUnavailableError
from hw_bridge.g1_motors import ARM_SDK_TOPIC, LOWSTATE_TOPIC
from hw_bridge.sdk import INSTALL_HINT, LowCmd_, LowState_

__all__ = ["DdsLink", "cyclonedds_config"]


def cyclonedds_config(interface: str) -> str:
    """The cyclonedds XML of the SDK's ``ChannelConfigHasInterface`` for ``interface``, without its trace file."""
    multicast = "true" if interface == "lo" else "default"
    return ('<?xml version="1.0" encoding="UTF-8" ?><CycloneDDS><Domain Id="any"><General><Interfaces>'
            f'<NetworkInterface name="{interface}" priority="default" multicast="{multicast}"/>'
            "</Interfaces></General></Domain></CycloneDDS>")


class DdsLink:
    """A DDS participant with readers / writers for the G1's low-level topics.

    Args:
        domain_id: DDS domain (0 on a real G1).
        interface: network interface the robot is on (``eth0``, ``enp3s0``; ``lo`` for the emulator).

    Raises:
        DdsUnavailableError: the domain cannot be created (bad interface name, binding missing).
    """

    def __init__(self, domain_id: int, interface: str) -> None:
        try:
            from cyclonedds.domain import Domain, DomainParticipant
        except ImportError as exc:  # pragma: no cover
            raise DdsUnavailableError(f"cyclonedds is not importable ({exc}); {INSTALL_HINT}") from exc
        from cyclonedds.core import DDSException

        self.domain_id = int(domain_id)
        self.interface = interface
        try:
            self._domain = Domain(self.domain_id, cyclonedds_config(interface))
            self.participant = DomainParticipant(self.domain_id)
        except DDSException as exc:
            raise DdsUnavailableError(
                f"cannot open DDS domain {domain_id} on interface {interface!r}: {exc} "
                "(check `ip link`: the interface must exist, be up and multicast-capable)") from exc
        self._topics: dict[str, Any] = {}
        self._pub_reader: Any = None

    def topic(self, name: str, msg_type: Any) -> Any:
        """The (cached) topic ``name`` of ``msg_type``."""
        from cyclonedds.topic import Topic

        if name not in self._topics:
            self._topics[name] = Topic(self.participant, name, msg_type)
        return self._topics[name]

    def lowstate_reader(self, depth: int = 1) -> Any:
        """A reader of ``rt/lowstate`` (``unitree_hg`` LowState_), keeping the newest ``depth`` samples."""
        return self.reader(LOWSTATE_TOPIC, LowState_, depth)

    def arm_sdk_writer(self) -> Any:
        """The ``rt/arm_sdk`` writer (``unitree_hg`` LowCmd_). Never created in a dry run."""
        from cyclonedds.pub import DataWriter

        return DataWriter(self.participant, self.topic(ARM_SDK_TOPIC, LowCmd_))

    @staticmethod
    def matched_readers(writer: Any) -> int:
        """How many readers DDS discovery has matched with ``writer`` so far.

        A sample written before a reader matched never reaches it (volatile durability, as the SDK
        uses), so a writer's first samples are only worth sending once this is > 0.
        """
        return int(writer.get_publication_matched_status().current_count)

    def reader(self, name: str, msg_type: Any, depth: int = 1) -> Any:
        """A reader of topic ``name`` with KeepLast(``depth``) history and otherwise default QoS."""
        from cyclonedds.qos import Policy, Qos
        from cyclonedds.sub import DataReader

        return DataReader(self.participant, self.topic(name, msg_type), qos=Qos(Policy.History.KeepLast(depth)))

    def writer(self, name: str, msg_type: Any) -> Any:
        """A writer of topic ``name`` with default QoS."""
        from cyclonedds.pub import DataWriter

        return DataWriter(self.participant, self.topic(name, msg_type))

    @staticmethod
    def take_valid(reader: Any, n: int = 64) -> list[Any]:
        """Every valid sample waiting in ``reader`` (oldest first), dropping dispose/unregister notices."""
        return [s for s in reader.take(n) if type(s).__name__ != "InvalidSample"]

    def foreign_writers(self, topic_name: str) -> list[str]:
        """Alive writers of ``topic_name`` that belong to another participant (from DDS discovery).

        Returns:
            One description per writer: ``"<participant guid> (<type name>)"``.
        """
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState

        if self._pub_reader is None:
            self._pub_reader = BuiltinDataReader(self.participant, BuiltinTopicDcpsPublication)
            self._alive = ReadCondition(self._pub_reader, SampleState.Any | ViewState.Any | InstanceState.Alive)
        own = str(self.participant.guid)
        found = []
        for pub in self._pub_reader.read(256, condition=self._alive):
            if type(pub).__name__ == "InvalidSample" or pub.topic_name != topic_name:
                continue
            if str(pub.participant_key) != own:
                found.append(f"{pub.participant_key} ({pub.type_name})")
        return sorted(set(found))
