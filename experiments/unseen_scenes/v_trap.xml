<!--
  v_trap: written for this check, not a shipped scene. A 5 m x 5 m room with a V-shaped trap
  (two walls meeting at 60 degrees, its 1.4 m mouth toward the starts) between the starts (south)
  and the goals (north), and a 90-degree pocket in the east wall: concave corners a robot driving
  at its goal, or following a wall, runs into. For the TurtleBot3.
-->
<mujoco model="v_trap">
  <custom>
    <text name="safenav_robots" data="turtlebot3"/>
    <numeric name="safenav_layout_jitter" data="0"/>
  </custom>
  <default>
    <default class="wall"><geom type="box" rgba="0.55 0.45 0.35 1"/></default>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05"/>
    <body name="wall_north" pos="0 2.55 0.25"><geom class="wall" size="2.6 0.05 0.25"/></body>
    <body name="wall_south" pos="0 -2.55 0.25"><geom class="wall" size="2.6 0.05 0.25"/></body>
    <body name="wall_east" pos="2.55 0 0.25"><geom class="wall" size="0.05 2.5 0.25"/></body>
    <body name="wall_west" pos="-2.55 0 0.25"><geom class="wall" size="0.05 2.5 0.25"/></body>
    <!-- the V: each arm 1.4 m long, 30 degrees off the y axis, meeting at (0, 0.9) -->
    <body name="wall_v_left" pos="-0.35 0.294 0.25" euler="0 0 60"><geom class="wall" size="0.7 0.03 0.25"/></body>
    <body name="wall_v_right" pos="0.35 0.294 0.25" euler="0 0 -60"><geom class="wall" size="0.7 0.03 0.25"/></body>
    <!-- a 0.5 m x 0.5 m pocket in the east wall at y = 1.2: two walls meeting at 90 degrees -->
    <body name="wall_pocket_south" pos="2.25 0.95 0.25"><geom class="wall" size="0.3 0.03 0.25"/></body>
    <body name="wall_pocket_north" pos="2.25 1.45 0.25"><geom class="wall" size="0.3 0.03 0.25"/></body>
    <body name="obstacle_post" pos="-1.4 -0.6 0.25"><geom class="wall" type="cylinder" size="0.12 0.25"/></body>
    <site name="bounds" type="box" pos="0 0 0" size="2.6 2.6 0.01" rgba="0 0 0 0"/>
    <site name="start_region" type="box" pos="0 -1.8 0.001" size="1.6 0.4 0.001" rgba="0 0 0 0"/>
    <site name="goal_region" type="box" pos="0 1.9 0.001" size="1.6 0.3 0.001" rgba="0 0 0 0"/>
    <site name="goal_region_pocket" type="box" pos="2.3 1.2 0.001" size="0.1 0.1 0.001" rgba="0 0 0 0"/>
  </worldbody>
</mujoco>
