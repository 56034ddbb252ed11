<!--
  lake_buoys: a 16 m x 16 m stretch of lake between straight banks, with mooring buoys and
  two rocks. For the aquatic drone; see open_room.xml for the scene convention. The water
  surface is a site (visual only: no contact, and the lidar does not see it); the lake bed is a
  visual geom two metres down.
-->
<mujoco model="lake_buoys">
  <visual>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.6 0.6 0.6"/>
  </visual>
  <asset>
    <material name="bank" rgba="0.45 0.55 0.3 1"/>
    <material name="buoy" rgba="0.95 0.35 0.1 1"/>
    <material name="rock" rgba="0.5 0.5 0.5 1"/>
    <material name="bed" rgba="0.35 0.3 0.2 1"/>
  </asset>
  <custom>
    <text name="safenav_robots" data="aquatic_drone"/>
    <numeric name="safenav_layout_jitter" data="1.0"/>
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
    <site name="water_surface" type="box" size="8 8 0.001" rgba="0.15 0.4 0.65 0.45"/>
    <camera name="top" pos="0 0 21"/>

    <body name="wall_bank_north" pos="0 8.25 0"><geom class="bank" size="8.5 0.25 1.0"/></body>
    <body name="wall_bank_south" pos="0 -8.25 0"><geom class="bank" size="8.5 0.25 1.0"/></body>
    <body name="wall_bank_east" pos="8.25 0 0"><geom class="bank" size="0.25 8.0 1.0"/></body>
    <body name="wall_bank_west" pos="-8.25 0 0"><geom class="bank" size="0.25 8.0 1.0"/></body>

    <body name="obstacle_buoy_1" pos="-3.5 3.0 0"><geom class="buoy"/></body>
    <body name="obstacle_buoy_2" pos="2.5 4.0 0"><geom class="buoy"/></body>
    <body name="obstacle_buoy_3" pos="0.0 0.0 0"><geom class="buoy"/></body>
    <body name="obstacle_buoy_4" pos="4.0 -2.5 0"><geom class="buoy"/></body>
    <body name="obstacle_buoy_5" pos="-2.5 -3.5 0"><geom class="buoy"/></body>
    <body name="obstacle_rock_1" pos="-5.0 -0.5 0"><geom class="rock" size="0.8 0.6 0.7"/></body>
    <body name="obstacle_rock_2" pos="5.0 3.0 0"><geom class="rock" size="0.6 0.9 0.6"/></body>

    <site name="bounds" type="box" size="8.5 8.5 0.01" rgba="0 0 0 0"/>
    <site name="start_region" type="box" pos="0 0 0.01" size="6.5 6.5 0.001" rgba="0.2 0.8 0.2 0.1" group="5"/>
    <site name="goal_region" type="box" pos="0 0 0.01" size="6.5 6.5 0.001" rgba="0.8 0.2 0.2 0.1" group="5"/>
  </worldbody>
</mujoco>
