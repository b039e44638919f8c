<?xml version="1.0"?>
<package format="2">
  <name>hosc</name>
  <version>0.1.0</version>
  <description>Robot and scene models of the hosc project (StarlETH, flat ground, tree stem).</description>
  <maintainer email="dev@hosc.invalid">hosc developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
