<?xml version="1.0" encoding="UTF-8"?>
<!-- Eclipse Cyclone DDS on this machine only: the loopback interface, no multicast, peers
     found by unicast on localhost (participant indices 0-30, one per process). The bridge
     uses it when CYCLONEDDS_URI is not set; to reach a dVRK on the network, set
     CYCLONEDDS_URI to a configuration of that network (docs/bridge.md). -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="localhost"/>
      </Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
