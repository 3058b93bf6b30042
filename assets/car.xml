<!-- A mid-size car for longitudinal driving: 1500 kg in all, four wheels of radius 0.3 m.

The chassis moves on three joints (slide x, slide z, hinge pitch): a free joint drifted sideways and spun
when locked wheels slid at low friction, and the planar joints are cheaper. Wheels are spheres (one contact
each). No geom collides by default (contype=conaffinity=0): the scene declares every contact as an explicit
<pair>, so that the road's friction, not MuJoCo's max-of-two rule, governs the tyre-road contacts.
Attached into a scene with a prefix ("lead/", "follower/"), so every name here is local. -->
<mujoco model="car">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="car">
      <geom contype="0" conaffinity="0" group="2"/>
      <default class="chassis">
        <!-- 4.6 m x 1.8 m x 1.2 m body, 0.2 m above the road at rest; massless (see the inertial). -->
        <geom type="box" size="2.3 0.9 0.6" pos="0 0 0.25" mass="0" rgba="0.75 0.12 0.1 1"/>
      </default>
      <default class="wheel">
        <!-- 25 kg sphere: I = 2/5 m r^2 = 0.9 kg m^2 about the axle. -->
        <geom type="sphere" size="0.3" mass="25" rgba="0.08 0.08 0.08 1"/>
        <joint type="hinge" axis="0 1 0" damping="0" armature="0"/>
      </default>
      <default class="wheel_drive">
        <!-- Torque per wheel in N m; the longitudinal controller stays well inside this range. -->
        <motor gear="1" ctrlrange="-4000 4000"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- Body origin = centre of mass, 0.55 m above the road as in a sedan (it sets the pitch load
         transfer under braking). Inertia of a uniform 1400 kg box of the chassis' size. -->
    <body name="chassis" childclass="car" pos="0 0 0.55">
      <inertial pos="0 0 0" mass="1400" diaginertia="546 2637 2847"/>
      <joint name="slide_x" type="slide" axis="1 0 0"/>
      <joint name="slide_z" type="slide" axis="0 0 1"/>
      <joint name="pitch" type="hinge" axis="0 1 0"/>
      <geom name="chassis" class="chassis"/>
      <site name="front_bumper" pos="2.3 0 0.25"/>
      <site name="rear_bumper" pos="-2.3 0 0.25"/>
      <camera name="driver" pos="0.3 0 0.95" xyaxes="0 -1 0 0 0 1"/>
      <body name="wheel_fl" pos="1.4 0.75 -0.25">
        <joint name="wheel_fl" class="wheel"/>
        <geom name="wheel_fl" class="wheel"/>
      </body>
      <body name="wheel_fr" pos="1.4 -0.75 -0.25">
        <joint name="wheel_fr" class="wheel"/>
        <geom name="wheel_fr" class="wheel"/>
      </body>
      <body name="wheel_rl" pos="-1.4 0.75 -0.25">
        <joint name="wheel_rl" class="wheel"/>
        <geom name="wheel_rl" class="wheel"/>
      </body>
      <body name="wheel_rr" pos="-1.4 -0.75 -0.25">
        <joint name="wheel_rr" class="wheel"/>
        <geom name="wheel_rr" class="wheel"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="drive_fl" class="wheel_drive" joint="wheel_fl"/>
    <motor name="drive_fr" class="wheel_drive" joint="wheel_fr"/>
    <motor name="drive_rl" class="wheel_drive" joint="wheel_rl"/>
    <motor name="drive_rr" class="wheel_drive" joint="wheel_rr"/>
  </actuator>
</mujoco>
