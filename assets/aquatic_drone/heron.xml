<!--
  A Clearpath-Heron-like twin-hull surface vehicle. Parameters and their sources are in
  README.md beside this file. Body frame "base": origin midway between the two hull axes,
  x forward, z up; at rest the hull axes float 5 cm above the water line.

  The hydrodynamics are not MuJoCo's fluid model: tasks/hydrodynamics.py packs the
  <custom> numerics below into one vector that a compiled mjcb_passive callback reads
  (drag against the water current, buoyancy from the hulls' submerged cross-sections).
  safenav attaches this file to a lake scene programmatically (tasks/model_builder.py).
-->
<mujoco model="heron">
  <compiler angle="radian" autolimits="true"/>

  <custom>
    <!-- water density (kg/m^3) and buoyancy coefficient C_b -->
    <numeric name="hydro_rho" data="1000"/>
    <numeric name="hydro_buoyancy" data="1.0"/>
    <!-- quadratic drag coefficients C_Fx C_Fy C_Fz C_Mx C_My C_Mz -->
    <numeric name="hydro_drag" data="0.93 1.0 1.0 1.0 1.0 0.9"/>
    <!-- reference areas A_x A_y A_z (m^2) and moment coefficients I_x I_y I_z (m^5) -->
    <numeric name="hydro_area" data="0.05 0.27 0.65 0.02 0.05 0.02"/>
    <!-- linear damping: surge sway heave (N s/m), roll pitch yaw (N m s); heave, roll and
         pitch only, so that the vertical modes settle (VRX uses linear terms likewise) -->
    <numeric name="hydro_linear" data="0 0 200 30 30 0"/>
    <!-- hulls: count, radius, length (m), samples per hull; then x y z of each hull axis centre -->
    <numeric name="hydro_hulls" data="2 0.12 1.35 8"/>
    <numeric name="hydro_hull_centres" data="0 0.39 0  0 -0.39 0"/>
    <!-- water current (world frame): uniform cx cy (m/s), then a cellular field's amplitude (m/s),
         wavelength (m) and phase; still water here, the task draws one per episode -->
    <numeric name="hydro_current" data="0 0 0 0 0"/>
    <!-- distance between the two thrusters (m) -->
    <numeric name="motor_distance" data="0.756"/>
  </custom>

  <default>
    <default class="heron">
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" density="0" friction="0.5 0.005 0.0001"/>
      </default>
      <default class="thruster">
        <!-- force along the site's x axis; the 50 ms filter is the motors' first-order lag -->
        <general dyntype="filterexact" dynprm="0.05" gear="1 0 0 0 0 0" ctrlrange="-19.9 33.6"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="heron">
      <freejoint name="root"/>
      <inertial pos="0 0 0.05" mass="28" diaginertia="4.3 3.6 6.6"/>

      <geom name="hull_left" class="collision" type="capsule" size="0.12 0.555" pos="0 0.39 0"
            quat="0.7071068 0 0.7071068 0"/>
      <geom name="hull_right" class="collision" type="capsule" size="0.12 0.555" pos="0 -0.39 0"
            quat="0.7071068 0 0.7071068 0"/>
      <geom name="deck" class="collision" type="box" size="0.45 0.3 0.04" pos="0 0 0.16"/>

      <geom class="visual" type="capsule" size="0.12 0.555" pos="0 0.39 0" quat="0.7071068 0 0.7071068 0" rgba="0.9 0.75 0.1 1"/>
      <geom class="visual" type="capsule" size="0.12 0.555" pos="0 -0.39 0" quat="0.7071068 0 0.7071068 0" rgba="0.9 0.75 0.1 1"/>
      <geom class="visual" type="box" size="0.45 0.3 0.04" pos="0 0 0.16" rgba="0.2 0.2 0.2 1"/>
      <geom class="visual" type="box" size="0.12 0.1 0.08" pos="0 0 0.28" rgba="0.3 0.3 0.3 1"/>

      <site name="thruster_left" pos="-0.53 0.378 -0.05" size="0.03" group="4"/>
      <site name="thruster_right" pos="-0.53 -0.378 -0.05" size="0.03" group="4"/>
      <site name="lidar" pos="0 0 0.38" size="0.02" group="4"/>
    </body>
  </worldbody>

  <actuator>
    <general name="thruster_left" class="thruster" site="thruster_left"/>
    <general name="thruster_right" class="thruster" site="thruster_right"/>
  </actuator>
</mujoco>
