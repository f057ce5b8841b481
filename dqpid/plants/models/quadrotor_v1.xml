<!-- Hector-like quadrotor, version 1 (no meshes).
     Mass and inertia from hector_quadrotor_description (1.477 kg; 0.01152 / 0.01152 / 0.0218);
     "+" layout with the rotors 0.275 m from the centre: 1 = +x, 2 = +y, 3 = -x, 4 = -y.
     Each rotor is a motor on its thrust site: force along body z plus a yaw reaction of
     0.01 N·m per N (Hector's small-signal torque/thrust ratio), sign + for 1 and 3, - for 2 and
     4. ctrlrange 0..7.5 N per rotor is Hector's 30 N thrust limit. Drag is not modelled here:
     the simulator applies Hector's quadratic drag through xfrc_applied. The only collider is the
     landing box (it rests on the floor before take-off). -->
<mujoco model="quadrotor_v1">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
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
    <material name="body" rgba="0.2 0.2 0.25 1"/>
    <material name="front" rgba="0.9 0.2 0.1 1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 1" material="grid"/>

    <body name="base" pos="0 0 0.05">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="1.477" diaginertia="0.01152 0.01152 0.0218"/>
      <geom name="landing" type="box" size="0.08 0.08 0.05" mass="0" material="body"/>
      <geom class="visual" type="capsule" fromto="-0.275 0 0.03 0.275 0 0.03" size="0.012"
            material="body"/>
      <geom class="visual" type="capsule" fromto="0 -0.275 0.03 0 0.275 0.03" size="0.012"
            material="body"/>
      <geom class="visual" type="cylinder" pos="0.275 0 0.04" size="0.1 0.004" material="front"/>
      <geom class="visual" type="cylinder" pos="0 0.275 0.04" size="0.1 0.004" material="body"/>
      <geom class="visual" type="cylinder" pos="-0.275 0 0.04" size="0.1 0.004" material="body"/>
      <geom class="visual" type="cylinder" pos="0 -0.275 0.04" size="0.1 0.004" material="body"/>
      <site name="imu" pos="0 0 0" size="0.02"/>
      <site name="thrust1" pos="0.275 0 0" size="0.01"/>
      <site name="thrust2" pos="0 0.275 0" size="0.01"/>
      <site name="thrust3" pos="-0.275 0 0" size="0.01"/>
      <site name="thrust4" pos="0 -0.275 0" size="0.01"/>
      <camera name="track" mode="trackcom" pos="-2 -2 1" xyaxes="1 -1 0 0.3 0.3 1"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="rotor1" site="thrust1" gear="0 0 1 0 0 0.01" ctrlrange="0 7.5"/>
    <motor name="rotor2" site="thrust2" gear="0 0 1 0 0 -0.01" ctrlrange="0 7.5"/>
    <motor name="rotor3" site="thrust3" gear="0 0 1 0 0 0.01" ctrlrange="0 7.5"/>
    <motor name="rotor4" site="thrust4" gear="0 0 1 0 0 -0.01" ctrlrange="0 7.5"/>
  </actuator>

  <sensor>
    <velocimeter name="body_linvel" site="imu"/>
    <gyro name="body_angvel" site="imu"/>
  </sensor>
</mujoco>
