<!--
  open_room: a 4 m x 4 m room with four pillars (ROBOTIS DRL stage 2 style). The easiest scene.

  safenav scene convention (README.md, "Scenes"):
    * geoms of bodies named "wall..." or "obstacle..." are obstacles: touching one is a collision;
      "obstacle..." bodies are movable, so a task may jitter them per episode (layout);
    * box sites named "start_region..." and "goal_region..." are where starts and goals are drawn;
    * an optional box site "bounds" gives the arena's extent (else: the walls' extent);
    * an optional <numeric name="safenav_layout_jitter"> is how far (m) obstacles may move.
-->
<mujoco model="open_room">
  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.82 0.82 0.80" rgb2="0.74 0.74 0.72"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
    <material name="wall" rgba="0.55 0.45 0.35 1"/>
    <material name="pillar" rgba="0.2 0.45 0.75 1"/>
  </asset>
  <custom>
    <text name="safenav_robots" data="turtlebot3"/>
    <numeric name="safenav_layout_jitter" data="0.3"/>
  </custom>
  <default>
    <default class="wall">
      <geom type="box" material="wall"/>
    </default>
    <default class="pillar">
      <geom type="cylinder" size="0.15 0.25" material="pillar"/>
    </default>
  </default>

  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor"/>
    <camera name="top" pos="0 0 5.6"/>

    <body name="wall_north" pos="0 2.05 0.25"><geom class="wall" size="2.1 0.05 0.25"/></body>
    <body name="wall_south" pos="0 -2.05 0.25"><geom class="wall" size="2.1 0.05 0.25"/></body>
    <body name="wall_east" pos="2.05 0 0.25"><geom class="wall" size="0.05 2.0 0.25"/></body>
    <body name="wall_west" pos="-2.05 0 0.25"><geom class="wall" size="0.05 2.0 0.25"/></body>

    <body name="obstacle_ne" pos="0.9 0.9 0.25"><geom class="pillar"/></body>
    <body name="obstacle_nw" pos="-0.9 0.9 0.25"><geom class="pillar"/></body>
    <body name="obstacle_se" pos="0.9 -0.9 0.25"><geom class="pillar"/></body>
    <body name="obstacle_sw" pos="-0.9 -0.9 0.25"><geom class="pillar"/></body>

    <site name="bounds" type="box" pos="0 0 0" size="2.1 2.1 0.01" rgba="0 0 0 0"/>
    <site name="start_region" type="box" pos="0 0 0.001" size="1.75 1.75 0.001" rgba="0.2 0.8 0.2 0.15" group="5"/>
    <site name="goal_region" type="box" pos="0 0 0.001" size="1.75 1.75 0.001" rgba="0.8 0.2 0.2 0.15" group="5"/>
  </worldbody>
</mujoco>
