<!-- Clearpath Husky A200, "H4" skid-steer contact model, version 1 (no meshes).
     Masses and inertias from the husky_description URDF; the chassis CoM is put at y = 0 on
     purpose (the URDF's -0.085 m makes the robot drive forward while turning in place).
     Sphere wheel colliders and solimp 0.5 remove contact chatter while skidding; the stiff,
     torque-limited velocity servos stand in for Gazebo's SetVelocity wheel joints.
     Actuator order is fixed: front_left, front_right, rear_left, rear_right. -->
<mujoco model="husky_v1">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="pyramidal"/>

  <default>
    <geom condim="3" friction="1 0.005 0.0001" solref="0.02 1" solimp="0.5 0.95 0.01"/>
    <joint armature="0.05"/>
    <default class="wheel">
      <joint type="hinge" axis="0 1 0"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" mass="0"/>
    </default>
  </default>

  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.25 0.28 0.3" rgb2="0.35 0.38 0.4"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
    <material name="yellow" rgba="0.95 0.75 0.1 1"/>
    <material name="black" rgba="0.1 0.1 0.1 1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 1" material="grid"/>

    <!-- base_link origin 0.1323 m above the ground: wheel axle 0.03282 m above it, r 0.1651 -->
    <body name="chassis" pos="0 0 0.1323">
      <freejoint name="root"/>
      <inertial pos="-0.00065 0 0.062" mass="46.034"
                fullinertia="0.6022 1.7386 2.0296 -0.02364 -0.1197 -0.001544"/>
      <geom name="chassis" type="box" size="0.4937 0.28545 0.061875" pos="0 0 0.061875"
            material="yellow" mass="0"/>
      <site name="imu" pos="0 0 0" size="0.02"/>
      <camera name="track" mode="trackcom" pos="-3 -3 2" xyaxes="1 -1 0 0.4 0.4 1"/>

      <body name="front_left_wheel" pos="0.256 0.2854 0.03282">
        <joint name="front_left_wheel" class="wheel"/>
        <inertial pos="0 0 0" mass="2.637" diaginertia="0.02467 0.04411 0.02467"/>
        <geom name="front_left_wheel" type="sphere" size="0.1651" mass="0" rgba="0 0 0 0"/>
        <geom class="visual" type="cylinder" size="0.1651 0.05715" zaxis="0 1 0" material="black"/>
      </body>
      <body name="front_right_wheel" pos="0.256 -0.2854 0.03282">
        <joint name="front_right_wheel" class="wheel"/>
        <inertial pos="0 0 0" mass="2.637" diaginertia="0.02467 0.04411 0.02467"/>
        <geom name="front_right_wheel" type="sphere" size="0.1651" mass="0" rgba="0 0 0 0"/>
        <geom class="visual" type="cylinder" size="0.1651 0.05715" zaxis="0 1 0" material="black"/>
      </body>
      <body name="rear_left_wheel" pos="-0.256 0.2854 0.03282">
        <joint name="rear_left_wheel" class="wheel"/>
        <inertial pos="0 0 0" mass="2.637" diaginertia="0.02467 0.04411 0.02467"/>
        <geom name="rear_left_wheel" type="sphere" size="0.1651" mass="0" rgba="0 0 0 0"/>
        <geom class="visual" type="cylinder" size="0.1651 0.05715" zaxis="0 1 0" material="black"/>
      </body>
      <body name="rear_right_wheel" pos="-0.256 -0.2854 0.03282">
        <joint name="rear_right_wheel" class="wheel"/>
        <inertial pos="0 0 0" mass="2.637" diaginertia="0.02467 0.04411 0.02467"/>
        <geom name="rear_right_wheel" type="sphere" size="0.1651" mass="0" rgba="0 0 0 0"/>
        <geom class="visual" type="cylinder" size="0.1651 0.05715" zaxis="0 1 0" material="black"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="front_left" joint="front_left_wheel" kv="200" forcerange="-60 60"/>
    <velocity name="front_right" joint="front_right_wheel" kv="200" forcerange="-60 60"/>
    <velocity name="rear_left" joint="rear_left_wheel" kv="200" forcerange="-60 60"/>
    <velocity name="rear_right" joint="rear_right_wheel" kv="200" forcerange="-60 60"/>
  </actuator>

  <sensor>
    <velocimeter name="body_linvel" site="imu"/>
    <gyro name="body_angvel" site="imu"/>
  </sensor>
</mujoco>
