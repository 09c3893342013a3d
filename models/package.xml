<?xml version="1.0"?>
<package format="2">
  <name>fallplan</name>
  <version>0.1.0</version>
  <description>Rooms, robot and walker models of fallplan.</description>
  <maintainer email="fallplan@example.org">fallplan</maintainer>
  <license>BSD-3-Clause</license>
</package>
