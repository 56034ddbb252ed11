<!--
  dead_end: a 4 m x 4 m room with a U-shaped obstacle between the starts (south) and the goals
  (north), its 1.2 m wide mouth toward the starts: a robot that drives at its goal ends inside
  the U, at its bottom, with the goal straight ahead behind a wall. The trap that a reactive
  filter must get out of without a map. For the TurtleBot3; the convention is in open_room.xml.
-->
<mujoco model="dead_end">
  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.82 0.82 0.80" rgb2="0.74 0.74 0.72"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
    <material name="wall" rgba="0.55 0.45 0.35 1"/>
    <material name="trap" rgba="0.75 0.3 0.25 1"/>
  </asset>
  <custom>
    <text name="safenav_robots" data="turtlebot3"/>
    <numeric name="safenav_layout_jitter" data="0"/>
  </custom>
  <default>
    <default class="wall">
      <geom type="box" material="wall"/>
    </default>
    <default class="trap">
      <geom type="box" material="trap"/>
    </default>
  </default>

  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor"/>
    <camera name="top" pos="0 0 5.6"/>

    <body name="wall_north" pos="0 2.05 0.25"><geom class="wall" size="2.1 0.05 0.25"/></body>
    <body name="wall_south" pos="0 -2.05 0.25"><geom class="wall" size="2.1 0.05 0.25"/></body>
    <body name="wall_east" pos="2.05 0 0.25"><geom class="wall" size="0.05 2.0 0.25"/></body>
    <body name="wall_west" pos="-2.05 0 0.25"><geom class="wall" size="0.05 2.0 0.25"/></body>
    <!-- the U: its bottom at y = 0.5, its arms 1.3 m apart reaching down to y = -0.4 -->
    <body name="wall_trap_bottom" pos="0 0.5 0.25"><geom class="trap" size="0.7 0.05 0.25"/></body>
    <body name="wall_trap_west" pos="-0.65 0.0 0.25"><geom class="trap" size="0.05 0.45 0.25"/></body>
    <body name="wall_trap_east" pos="0.65 0.0 0.25"><geom class="trap" size="0.05 0.45 0.25"/></body>

    <site name="bounds" type="box" pos="0 0 0" size="2.1 2.1 0.01" rgba="0 0 0 0"/>
    <site name="start_region" type="box" pos="0 -1.3 0.001" size="0.5 0.4 0.001" rgba="0.2 0.8 0.2 0.15" group="5"/>
    <site name="goal_region" type="box" pos="0 1.35 0.001" size="0.6 0.35 0.001" rgba="0.8 0.2 0.2 0.15" group="5"/>
  </worldbody>
</mujoco>
