<!--
  TurtleBot3 Burger (ROBOTIS). Every physical parameter and where it comes from is listed in
  README.md beside this file. The body frame "base" sits on the floor under the wheel axle
  centre (ROBOTIS' base_footprint); x forward, z up.

  This file is a robot, not a scene: safenav attaches it to a scene programmatically
  (tasks/model_builder.py), which also adds the lidar rays under the "lidar" site and sets the
  simulator options (timestep 0.005 s, implicitfast) on the combined model.
-->
<mujoco model="turtlebot3_burger">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="burger">
      <joint damping="0.0001" armature="0.0001"/>
      <geom solref="0.01 1"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" density="0"/>
        <default class="wheel">
          <geom type="ellipsoid" size="0.033 0.033 0.009" friction="1.0 0.005 0.0001" condim="3"/>
        </default>
        <default class="caster">
          <!-- a passive ball: frictionless so it never fights the wheels; priority makes its
               condim/friction win over the floor's (MuJoCo otherwise takes the max) -->
          <geom type="sphere" size="0.005" condim="1" friction="0 0 0" priority="1"/>
        </default>
      </default>
      <default class="wheel_motor">
        <!-- Dynamixel XL430-W250 in velocity mode: 61 rpm max = 6.67 rad/s. A stiff velocity
             servo (kv 1 N m s/rad) on a command that first passes a 50 ms first-order lag, its
             torque capped at 0.12 N m, 80 % of the traction limit mu m g r / 2 (1.0 x 1 kg x
             9.81 x 0.033 / 2 = 0.16 N m). Lag and cap stand in for the OpenCR firmware's acceleration profile:
             with a raw step the 1 kg robot hops, and with the motor's 1.4 N m stall torque the
             wheels slipped on every command reversal and the model "walked" (README). -->
        <general dyntype="filterexact" dynprm="0.05" gaintype="fixed" gainprm="1.0"
                 biastype="affine" biasprm="0 0 -1.0" ctrlrange="-6.67 6.67" forcerange="-0.12 0.12"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="burger">
      <freejoint name="root"/>
      <!-- base_link inertial from turtlebot3_burger.urdf, incl. the LDS and caster masses -->
      <inertial pos="-0.032 0 0.080" mass="0.9447" diaginertia="0.0024 0.0023 0.0021"/>

      <!-- footprint hull: ROBOTIS' robot_radius 0.105 m around the axle centre, lifted off the
           floor so that it only ever touches obstacles -->
      <geom name="hull" class="collision" type="cylinder" size="0.105 0.07" pos="0 0 0.085"/>

      <geom name="chassis_visual" class="visual" type="box" size="0.07 0.07 0.0715"
            pos="-0.032 0 0.08" rgba="0.25 0.25 0.25 1"/>
      <geom name="lds_visual" class="visual" type="cylinder" size="0.035 0.0105"
            pos="-0.032 0 0.172" rgba="0.1 0.1 0.1 1"/>
      <geom name="caster" class="caster" pos="-0.081 0 0.005"/>
      <site name="lidar" pos="-0.032 0 0.182" size="0.005" group="4"/>

      <body name="wheel_left" pos="0 0.08 0.033" quat="0.7071068 -0.7071068 0 0">
        <joint name="wheel_left" type="hinge" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="0.0285" diaginertia="1.1176e-05 1.1192e-05 2.0713e-05"/>
        <geom name="wheel_left" class="wheel"/>
        <geom class="visual" type="cylinder" size="0.033 0.009" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="wheel_right" pos="0 -0.08 0.033" quat="0.7071068 -0.7071068 0 0">
        <joint name="wheel_right" type="hinge" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="0.0285" diaginertia="1.1176e-05 1.1192e-05 2.0713e-05"/>
        <geom name="wheel_right" class="wheel"/>
        <geom class="visual" type="cylinder" size="0.033 0.009" rgba="0.1 0.1 0.1 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="wheel_left" class="wheel_motor" joint="wheel_left"/>
    <general name="wheel_right" class="wheel_motor" joint="wheel_right"/>
  </actuator>
</mujoco>
