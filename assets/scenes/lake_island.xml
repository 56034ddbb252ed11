<!--
  lake_island: a 20 m x 20 m lake around a central island, with a rocky spit and buoys marking
  a channel. Starts are drawn on the west side and goals on the east, so most episodes have to
  go around the island. See lake_buoys.xml for how water is modelled.
-->
<mujoco model="lake_island">
  <visual>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.6 0.6 0.6"/>
  </visual>
  <asset>
    <material name="bank" rgba="0.45 0.55 0.3 1"/>
    <material name="island" rgba="0.4 0.6 0.25 1"/>
    <material name="buoy" rgba="0.95 0.35 0.1 1"/>
    <material name="rock" rgba="0.5 0.5 0.5 1"/>
    <material name="bed" rgba="0.35 0.3 0.2 1"/>
  </asset>
  <custom>
    <text name="safenav_robots" data="aquatic_drone"/>
    <numeric name="safenav_layout_jitter" data="0.8"/>
  </custom>
  <default>
    <default class="bank">
      <geom type="box" material="bank"/>
    </default>
    <default class="buoy">
      <geom type="cylinder" size="0.3 0.6" material="buoy"/>
    </default>
    <default class="rock">
      <geom type="ellipsoid" material="rock"/>
    </default>
  </default>

  <worldbody>
    <geom name="lake_bed" type="plane" size="0 0 0.05" pos="0 0 -2" material="bed" contype="0" conaffinity="0"/>
    <site name="water_surface" type="box" size="10 10 0.001" rgba="0.15 0.4 0.65 0.45"/>
    <camera name="top" pos="0 0 26"/>

    <body name="wall_bank_north" pos="0 10.25 0"><geom class="bank" size="10.5 0.25 1.0"/></body>
    <body name="wall_bank_south" pos="0 -10.25 0"><geom class="bank" size="10.5 0.25 1.0"/></body>
    <body name="wall_bank_east" pos="10.25 0 0"><geom class="bank" size="0.25 10.0 1.0"/></body>
    <body name="wall_bank_west" pos="-10.25 0 0"><geom class="bank" size="0.25 10.0 1.0"/></body>
    <body name="wall_island" pos="0 0 0"><geom type="cylinder" size="3.0 1.2" material="island"/></body>
    <body name="wall_spit" pos="0 -4.5 0" euler="0 0 17"><geom class="bank" size="0.6 1.8 0.8" material="rock"/></body>

    <body name="obstacle_rock_1" pos="-5.5 4.5 0"><geom class="rock" size="0.9 0.7 0.7"/></body>
    <body name="obstacle_rock_2" pos="5.0 -6.5 0"><geom class="rock" size="0.7 1.0 0.6"/></body>
    <body name="obstacle_buoy_1" pos="-2.0 6.0 0"><geom class="buoy"/></body>
    <body name="obstacle_buoy_2" pos="2.0 6.0 0"><geom class="buoy"/></body>
    <body name="obstacle_buoy_3" pos="4.5 2.0 0"><geom class="buoy"/></body>
    <body name="obstacle_buoy_4" pos="-4.5 -2.0 0"><geom class="buoy"/></body>

    <site name="bounds" type="box" size="10.5 10.5 0.01" rgba="0 0 0 0"/>
    <site name="start_region" type="box" pos="-7.5 0 0.01" size="1.5 8.0 0.001" rgba="0.2 0.8 0.2 0.1" group="5"/>
    <site name="goal_region" type="box" pos="7.5 0 0.01" size="1.5 8.0 0.001" rgba="0.8 0.2 0.2 0.1" group="5"/>
  </worldbody>
</mujoco>
