<!--
  doorway: a 4 m x 4 m room cut in two by a wall with one 0.35 m door (the TurtleBot3 is 0.21 m
  wide: 7 cm to spare on each side). Starts in the south half, goals in the north half, both
  within 0.6 m of the door's axis, so many straight lines to the goal go through the door and
  the rest need a detour to it. For the TurtleBot3; the scene convention is in open_room.xml.
-->
<mujoco model="doorway">
  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.82 0.82 0.80" rgb2="0.74 0.74 0.72"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
    <material name="wall" rgba="0.55 0.45 0.35 1"/>
  </asset>
  <custom>
    <text name="safenav_robots" data="turtlebot3"/>
    <numeric name="safenav_layout_jitter" data="0"/>
  </custom>
  <default>
    <default class="wall">
      <geom type="box" material="wall"/>
    </default>
  </default>

  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor"/>
    <camera name="top" pos="0 0 5.6"/>

    <body name="wall_north" pos="0 2.05 0.25"><geom class="wall" size="2.1 0.05 0.25"/></body>
    <body name="wall_south" pos="0 -2.05 0.25"><geom class="wall" size="2.1 0.05 0.25"/></body>
    <body name="wall_east" pos="2.05 0 0.25"><geom class="wall" size="0.05 2.0 0.25"/></body>
    <body name="wall_west" pos="-2.05 0 0.25"><geom class="wall" size="0.05 2.0 0.25"/></body>
    <!-- the dividing wall, 0.1 m thick, from x = -2 to the door at |x| < 0.175 and on to x = 2 -->
    <body name="wall_door_west" pos="-1.0875 0 0.25"><geom class="wall" size="0.9125 0.05 0.25"/></body>
    <body name="wall_door_east" pos="1.0875 0 0.25"><geom class="wall" size="0.9125 0.05 0.25"/></body>

    <site name="bounds" type="box" pos="0 0 0" size="2.1 2.1 0.01" rgba="0 0 0 0"/>
    <site name="start_region" type="box" pos="0 -1.1 0.001" size="0.6 0.5 0.001" rgba="0.2 0.8 0.2 0.15" group="5"/>
    <site name="goal_region" type="box" pos="0 1.1 0.001" size="0.6 0.5 0.001" rgba="0.8 0.2 0.2 0.15" group="5"/>
  </worldbody>
</mujoco>
