<!--
  corridors: a 5 m x 5 m room split by two staggered inner walls into an S-shaped corridor
  (ROBOTIS DRL stage 4 style), with pillars in the bends. Starts are drawn in the southern
  lane and goals in the northern one, so every episode has to thread the corridor. See
  open_room.xml for the scene convention.
-->
<mujoco model="corridors">
  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.82 0.82 0.80" rgb2="0.74 0.74 0.72"/>
    <material name="floor" texture="grid" texrepeat="10 10"/>
    <material name="wall" rgba="0.55 0.45 0.35 1"/>
    <material name="pillar" rgba="0.2 0.45 0.75 1"/>
  </asset>
  <custom>
    <text name="safenav_robots" data="turtlebot3"/>
    <numeric name="safenav_layout_jitter" data="0.15"/>
  </custom>
  <default>
    <default class="wall">
      <geom type="box" material="wall"/>
    </default>
    <default class="pillar">
      <geom type="cylinder" size="0.12 0.25" material="pillar"/>
    </default>
  </default>

  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor"/>
    <camera name="top" pos="0 0 6.8"/>

    <body name="wall_north" pos="0 2.55 0.25"><geom class="wall" size="2.6 0.05 0.25"/></body>
    <body name="wall_south" pos="0 -2.55 0.25"><geom class="wall" size="2.6 0.05 0.25"/></body>
    <body name="wall_east" pos="2.55 0 0.25"><geom class="wall" size="0.05 2.5 0.25"/></body>
    <body name="wall_west" pos="-2.55 0 0.25"><geom class="wall" size="0.05 2.5 0.25"/></body>
    <!-- inner walls: the lower one open at the east end, the upper one at the west end -->
    <body name="wall_inner_low" pos="-0.6 -0.85 0.25"><geom class="wall" size="1.9 0.05 0.25"/></body>
    <body name="wall_inner_high" pos="0.6 0.85 0.25"><geom class="wall" size="1.9 0.05 0.25"/></body>
    <body name="wall_stub" pos="0 0 0.25"><geom class="wall" size="0.05 0.4 0.25"/></body>

    <body name="obstacle_bend_east" pos="1.9 -0.85 0.25"><geom class="pillar"/></body>
    <body name="obstacle_bend_west" pos="-1.9 0.85 0.25"><geom class="pillar"/></body>
    <body name="obstacle_mid_low" pos="-0.2 -1.7 0.25"><geom class="pillar"/></body>
    <body name="obstacle_mid_high" pos="0.2 1.7 0.25"><geom class="pillar"/></body>

    <site name="bounds" type="box" pos="0 0 0" size="2.6 2.6 0.01" rgba="0 0 0 0"/>
    <site name="start_region" type="box" pos="0 -1.7 0.001" size="2.25 0.55 0.001" rgba="0.2 0.8 0.2 0.15" group="5"/>
    <site name="goal_region" type="box" pos="0 1.7 0.001" size="2.25 0.55 0.001" rgba="0.8 0.2 0.2 0.15" group="5"/>
  </worldbody>
</mujoco>
