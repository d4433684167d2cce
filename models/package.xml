<?xml version="1.0"?>
<package format="2">
  <name>drake_suture</name>
  <version>0.1.0</version>
  <description>MultibodyPlant models of the dVRK PSM (large needle driver) and MTMR used by drake_suture.</description>
  <maintainer email="dev@drake-suture.local">drake_suture developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
