<!--
  cluttered_room: a 5 m x 5 m room with twelve pillars and boxes. See open_room.xml for the
  scene convention.
-->
<mujoco model="cluttered_room">
  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.82 0.82 0.80" rgb2="0.74 0.74 0.72"/>
    <material name="floor" texture="grid" texrepeat="10 10"/>
    <material name="wall" rgba="0.55 0.45 0.35 1"/>
    <material name="pillar" rgba="0.2 0.45 0.75 1"/>
    <material name="crate" rgba="0.75 0.55 0.2 1"/>
  </asset>
  <custom>
    <text name="safenav_robots" data="turtlebot3"/>
    <numeric name="safenav_layout_jitter" data="0.25"/>
  </custom>
  <default>
    <default class="wall">
      <geom type="box" material="wall"/>
    </default>
    <default class="pillar">
      <geom type="cylinder" size="0.15 0.25" material="pillar"/>
    </default>
    <default class="crate">
      <geom type="box" size="0.2 0.2 0.25" material="crate"/>
    </default>
  </default>

  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor"/>
    <camera name="top" pos="0 0 6.8"/>

    <body name="wall_north" pos="0 2.55 0.25"><geom class="wall" size="2.6 0.05 0.25"/></body>
    <body name="wall_south" pos="0 -2.55 0.25"><geom class="wall" size="2.6 0.05 0.25"/></body>
    <body name="wall_east" pos="2.55 0 0.25"><geom class="wall" size="0.05 2.5 0.25"/></body>
    <body name="wall_west" pos="-2.55 0 0.25"><geom class="wall" size="0.05 2.5 0.25"/></body>

    <body name="obstacle_p1" pos="-1.6 1.5 0.25"><geom class="pillar"/></body>
    <body name="obstacle_p2" pos="0.1 1.7 0.25"><geom class="pillar" size="0.2 0.25"/></body>
    <body name="obstacle_p3" pos="1.6 0.9 0.25"><geom class="pillar"/></body>
    <body name="obstacle_p4" pos="-0.5 0.3 0.25"><geom class="pillar" size="0.12 0.25"/></body>
    <body name="obstacle_p5" pos="0.8 -0.6 0.25"><geom class="pillar"/></body>
    <body name="obstacle_p6" pos="-1.7 -1.1 0.25"><geom class="pillar" size="0.2 0.25"/></body>
    <body name="obstacle_p7" pos="0.3 -1.8 0.25"><geom class="pillar" size="0.12 0.25"/></body>
    <body name="obstacle_b1" pos="-1.0 1.0 0.25"><geom class="crate"/></body>
    <body name="obstacle_b2" pos="1.0 1.9 0.25" euler="0 0 23"><geom class="crate" size="0.3 0.15 0.25"/></body>
    <body name="obstacle_b3" pos="1.8 -1.6 0.25"><geom class="crate"/></body>
    <body name="obstacle_b4" pos="-0.9 -0.6 0.25" euler="0 0 -34"><geom class="crate" size="0.3 0.15 0.25"/></body>
    <body name="obstacle_b5" pos="-0.7 -2.0 0.25"><geom class="crate" size="0.15 0.15 0.25"/></body>

    <site name="bounds" type="box" pos="0 0 0" size="2.6 2.6 0.01" rgba="0 0 0 0"/>
    <site name="start_region" type="box" pos="0 0 0.001" size="2.25 2.25 0.001" rgba="0.2 0.8 0.2 0.15" group="5"/>
    <site name="goal_region" type="box" pos="0 0 0.001" size="2.25 2.25 0.001" rgba="0.8 0.2 0.2 0.15" group="5"/>
  </worldbody>
</mujoco>
