<?xml version="1.0"?>
<package format="2">
  <name>drake_safety</name>
  <version>0.1.0</version>
  <description>
    Robot models for drake_safety (pre-collision safety on Drake). Resolves
    package://drake_safety/... URLs to this folder.
  </description>
  <maintainer email="drake-safety@example.com">drake_safety maintainers</maintainer>
  <license>BSD-3-Clause</license>
</package>
