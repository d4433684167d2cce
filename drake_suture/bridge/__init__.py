"""The simulation's arms on CRTK over ROS 2 (Eclipse Cyclone DDS; the ``ros2`` extra).

:mod:`~drake_suture.bridge.messages` the ROS 2 message types, :mod:`~drake_suture.bridge.transport`
the DDS topics, :mod:`~drake_suture.bridge.mtm` a real MTM on the simulated console,
:mod:`~drake_suture.bridge.psm_server` the simulated PSM served to CRTK clients,
:mod:`~drake_suture.bridge.session` a session (``drake-suture bridge``). How to run it against a
dVRK: docs/bridge.md.
"""
