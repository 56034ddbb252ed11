<!--
  open_water: a lake with nothing within 100 m of the start, for checking the aquatic drone's
  hydrodynamics against closed-form answers (tests/test_hydrodynamics.py,
  benchmarks/sim_bench.py). One far bank and one far buoy satisfy the scene convention.
-->
<mujoco model="open_water">
  <custom>
    <text name="safenav_robots" data="aquatic_drone"/>
  </custom>
  <worldbody>
    <site name="water_surface" type="box" size="100 100 0.001" rgba="0.2 0.4 0.7 0.4"/>
    <body name="wall_far" pos="150 0 0"><geom type="box" size="0.5 100 1"/></body>
    <body name="obstacle_buoy" pos="0 -120 0"><geom type="cylinder" size="0.3 0.6"/></body>
    <site name="start_region" type="box" size="5 5 0.01"/>
    <site name="goal_region" type="box" pos="60 0 0" size="5 5 0.01"/>
    <site name="bounds" type="box" pos="25 -10 0" size="126 111 0.01" rgba="0 0 0 0"/>
  </worldbody>
</mujoco>
