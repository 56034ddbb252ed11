<!--
  harbour: written for this check, not a shipped scene. A 24 m x 20 m basin whose north half is a
  harbour behind a breakwater with a 3.4 m entrance, two rows of mooring posts (0.25 m) inside
  and a pier; starts in the open water south, goals between the posts. For the aquatic drone.
-->
<mujoco model="harbour">
  <custom>
    <text name="safenav_robots" data="aquatic_drone"/>
    <numeric name="safenav_layout_jitter" data="0"/>
  </custom>
  <worldbody>
    <site name="water_surface" type="box" size="12 10 0.001" rgba="0.2 0.4 0.7 0.4"/>
    <body name="wall_north" pos="0 10.5 0"><geom type="box" size="12.5 0.5 1"/></body>
    <body name="wall_south" pos="0 -10.5 0"><geom type="box" size="12.5 0.5 1"/></body>
    <body name="wall_east" pos="12.5 0 0"><geom type="box" size="0.5 10 1"/></body>
    <body name="wall_west" pos="-12.5 0 0"><geom type="box" size="0.5 10 1"/></body>
    <!-- the breakwater at y = 2, its entrance at x = 1.7 .. 5.1 -->
    <body name="wall_breakwater_west" pos="-5.15 2 0"><geom type="box" size="6.85 0.4 1"/></body>
    <body name="wall_breakwater_east" pos="8.55 2 0"><geom type="box" size="3.45 0.4 1"/></body>
    <body name="wall_pier" pos="-6 7 0"><geom type="box" size="0.6 3 1"/></body>
    <body name="obstacle_post_1" pos="-2 5 0"><geom type="cylinder" size="0.25 0.8"/></body>
    <body name="obstacle_post_2" pos="0.5 5 0"><geom type="cylinder" size="0.25 0.8"/></body>
    <body name="obstacle_post_3" pos="3 5 0"><geom type="cylinder" size="0.25 0.8"/></body>
    <body name="obstacle_post_4" pos="5.5 5 0"><geom type="cylinder" size="0.25 0.8"/></body>
    <body name="obstacle_post_5" pos="-2 8 0"><geom type="cylinder" size="0.25 0.8"/></body>
    <body name="obstacle_post_6" pos="0.5 8 0"><geom type="cylinder" size="0.25 0.8"/></body>
    <body name="obstacle_post_7" pos="3 8 0"><geom type="cylinder" size="0.25 0.8"/></body>
    <body name="obstacle_post_8" pos="5.5 8 0"><geom type="cylinder" size="0.25 0.8"/></body>
    <site name="start_region" type="box" pos="-2 -6 0.01" size="6 2.5 0.01"/>
    <site name="goal_region" type="box" pos="1.75 6.5 0.01" size="3.5 0.6 0.01"/>
    <site name="bounds" type="box" pos="0 0 0" size="12 10 0.01" rgba="0 0 0 0"/>
  </worldbody>
</mujoco>
