<!-- Highway scene: a straight road and two cars, "lead/" ahead of "follower/", both from car.xml.

Solver settings are the ones measured stable for 300 s at 35 m/s with locking wheels (shared/DESIGN.md
section 3): 5 ms Euler steps, elliptic friction cone, impratio 100, Newton with default iterations.
All contacts are explicit pairs. Tyre-road pairs carry the road friction (set per world at every reset);
solreffriction="0.2 1" stops sliding contacts from lifting the car. -->
<mujoco model="highway">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="Euler" cone="elliptic" impratio="100" solver="Newton"/>
  <size memory="2M" nuserdata="4"/>
  <!-- The road is 20 km long, which would make MuJoCo's automatic extent (and so its clipping planes)
       kilometres deep; rendering is about the two cars, so the extent is set to their scale. -->
  <statistic extent="20" center="30 0 1"/>
  <visual>
    <global offwidth="1280" offheight="720"/>
    <quality shadowsize="1024"/>
    <map znear="0.01" zfar="60"/>
  </visual>

  <asset>
    <model name="car" file="car.xml"/>
    <texture name="asphalt" type="2d" builtin="checker" rgb1="0.2 0.2 0.22" rgb2="0.34 0.34 0.36"
             width="64" height="64" mark="edge" markrgb="0.9 0.9 0.9"/>
    <material name="asphalt" texture="asphalt" texrepeat="2000 2" texuniform="false"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.95 0.95 1" width="64" height="64"/>
  </asset>

  <worldbody>
    <light name="sun" directional="true" pos="0 0 50" dir="0.3 0.2 -1"/>
    <!-- Plane collision is infinite; the size only bounds what is drawn (20 km x 8 m). -->
    <geom name="road" type="plane" size="10000 4 0.1" pos="9000 0 0" material="asphalt"
          contype="0" conaffinity="0"/>
    <frame name="follower_start" pos="0 0 0">
      <attach model="car" body="chassis" prefix="follower/"/>
    </frame>
    <frame name="lead_start" pos="60 0 0">
      <attach model="car" body="chassis" prefix="lead/"/>
    </frame>
  </worldbody>

  <contact>
    <pair name="follower/tyre_fl" geom1="road" geom2="follower/wheel_fl" condim="3" solreffriction="0.2 1"/>
    <pair name="follower/tyre_fr" geom1="road" geom2="follower/wheel_fr" condim="3" solreffriction="0.2 1"/>
    <pair name="follower/tyre_rl" geom1="road" geom2="follower/wheel_rl" condim="3" solreffriction="0.2 1"/>
    <pair name="follower/tyre_rr" geom1="road" geom2="follower/wheel_rr" condim="3" solreffriction="0.2 1"/>
    <pair name="lead/tyre_fl" geom1="road" geom2="lead/wheel_fl" condim="3" solreffriction="0.2 1"/>
    <pair name="lead/tyre_fr" geom1="road" geom2="lead/wheel_fr" condim="3" solreffriction="0.2 1"/>
    <pair name="lead/tyre_rl" geom1="road" geom2="lead/wheel_rl" condim="3" solreffriction="0.2 1"/>
    <pair name="lead/tyre_rr" geom1="road" geom2="lead/wheel_rr" condim="3" solreffriction="0.2 1"/>
    <!-- Body-on-body: the rear-end collision. Friction 0.5 between painted panels. -->
    <pair name="rear_end" geom1="follower/chassis" geom2="lead/chassis" condim="3" friction="0.5 0.5"/>
  </contact>

  <sensor>
    <!-- Fires on the first step after the bumpers overlap. -->
    <contact name="rear_end" geom1="follower/chassis" geom2="lead/chassis" data="found"/>
  </sensor>
</mujoco>
