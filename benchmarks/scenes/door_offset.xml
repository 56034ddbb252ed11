<!--
  door_offset: a check scene for the boundary follower, not one of the shipped task scenes. A 4 m
  room cut by a wall (y = 0.3 m) with one 0.38 m door at x = 0.51-0.89 m; starts south of the
  wall and goals north of it, both at x from -1.1 to 0.5 m, so that every straight line to the
  goal meets the wall west of the door and the way through lies along the wall, away from where
  the robot meets it (docs/design.md, "Leaving deadlocks"). For the TurtleBot3.
-->
<mujoco model="door_offset">
  <custom>
    <text name="safenav_robots" data="turtlebot3"/>
    <numeric name="safenav_layout_jitter" data="0"/>
  </custom>
  <default>
    <default class="wall"><geom type="box" rgba="0.55 0.45 0.35 1"/></default>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05"/>
    <body name="wall_north" pos="0 2.05 0.25"><geom class="wall" size="2.1 0.05 0.25"/></body>
    <body name="wall_south" pos="0 -2.05 0.25"><geom class="wall" size="2.1 0.05 0.25"/></body>
    <body name="wall_east" pos="2.05 0 0.25"><geom class="wall" size="0.05 2.0 0.25"/></body>
    <body name="wall_west" pos="-2.05 0 0.25"><geom class="wall" size="0.05 2.0 0.25"/></body>
    <body name="wall_door_west" pos="-0.745 0.3 0.25" euler="0 0 0"><geom class="wall" size="1.255 0.04 0.25"/></body>
    <body name="wall_door_east" pos="1.445 0.3 0.25"><geom class="wall" size="0.555 0.04 0.25"/></body>
    <body name="obstacle_crate" pos="-1.2 -1.0 0.15"><geom class="wall" size="0.15 0.15 0.15"/></body>
    <site name="bounds" type="box" pos="0 0 0" size="2.1 2.1 0.01" rgba="0 0 0 0"/>
    <site name="start_region" type="box" pos="-0.3 -1.1 0.001" size="0.8 0.5 0.001" rgba="0 0 0 0"/>
    <site name="goal_region" type="box" pos="-0.3 1.3 0.001" size="0.8 0.4 0.001" rgba="0 0 0 0"/>
  </worldbody>
</mujoco>
