<!-- passivelink: a 7-DOF arm (Panda-like) whose tool tip is the 1-DOF slave axis, against a wall.

Kinematics: the Franka Emika Panda's (Craig's modified Denavit-Hartenberg parameters: d1 = 0.333,
d3 = 0.316, a4 = 0.0825, a5 = -0.0825, d5 = 0.384, a7 = 0.088, flange d = 0.107 m) written as nested
bodies, with its joint ranges. Link masses are plausible (7 links, 16 kg, the heavy shoulder and
elbow links of a Panda-class arm); each link's inertia is that of a solid cylinder of its size
(radius 4-6 cm) about its frame's axes, not an identified one. Every joint has 0.5 N m s/rad of
viscous damping and 0.1 kg m^2 of reflected rotor inertia (armature). A probe tool (50 g, 10 cm,
tip sphere of 5 mm) is mounted on the flange through a force/torque sensor (site "tool_ft", the
sensors "tool_ft" and "tool_ft_torque"); the site "tool_tip" is the tip sphere's centre.

Pose "home" (keyframe): q = (0, -pi/4, 0, -3 pi/4, 0, pi/2, pi/4), the Panda's ready pose: the
tool points down, its tip at (0.3069, 0, 0.4903) m in the world (tests/test_mujoco_arm.py checks it).
The teleoperated axis is world +x (environment.mujoco.axis); x = 0 is the tip at home. The wall is
a rigid box whose face is at x = 10 mm + the tip radius from the home tip (the wall-contact
scenario's wall position): the tip sphere touches it when the slave is at x = 10 mm. Its contact is
frictionless (condim 1, a force along the wall normal only), with solref (4 ms, critically damped).

The task-space gains of plants/mujoco_arm.py live here, with the model they are tuned for
(custom numerics): the stiffness and damping holding the five task directions that are not
teleoperated (3 positions [N/m, N s/m], then 3 orientations [N m/rad, N m s/rad]) and the
null-space joint damping [N m s/rad].
-->
<mujoco model="arm7-wall">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81"/>
  <custom>
    <numeric name="task_stiffness" data="3000 3000 3000 300 300 300"/>
    <numeric name="task_damping" data="150 150 150 8 8 8"/>
    <numeric name="null_damping" data="2"/>
  </custom>
  <default>
    <joint axis="0 0 1" damping="0.5" armature="0.1"/>
    <geom contype="0" conaffinity="0" type="capsule" size="0.05"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.01" pos="0 0 0"/>
    <geom name="wall" type="box" size="0.02 0.3 0.3" pos="0.3418906 0 0.49"/>
    <body name="link0">
      <inertial pos="-0.04 0 0.06" mass="3" diaginertia="0.01 0.01 0.01"/>
      <geom fromto="0 0 0 0 0 0.25" size="0.06"/>
      <body name="link1" pos="0 0 0.333">
        <joint name="joint1" range="-2.8973 2.8973"/>
        <inertial pos="0.003875 0.002081 -0.04762" mass="4.97" diaginertia="0.04175 0.04175 0.008946"/>
        <geom fromto="0 0 -0.1 0 0 0" size="0.06"/>
        <body name="link2" quat="0.70710678 -0.70710678 0 0">
          <joint name="joint2" range="-1.7628 1.7628"/>
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.65" diaginertia="0.001804 0.001804 0.00117"/>
          <geom fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
          <body name="link3" pos="0 -0.316 0" quat="0.70710678 0.70710678 0 0">
            <joint name="joint3" range="-2.8973 2.8973"/>
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.23" diaginertia="0.02713 0.02713 0.005814"/>
            <geom fromto="0 0 -0.2 0 0 0" size="0.06"/>
            <body name="link4" pos="0.0825 0 0" quat="0.70710678 0.70710678 0 0">
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.59" diaginertia="0.02193 0.02193 0.006462"/>
              <geom fromto="0 0 0 -0.0825 0.2 0" size="0.055"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.70710678 -0.70710678 0 0">
                <joint name="joint5" range="-2.8973 2.8973"/>
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.23" diaginertia="0.009994 0.009994 0.001538"/>
                <geom fromto="0 0 -0.2 0 0 0" size="0.05"/>
                <body name="link6" quat="0.70710678 0.70710678 0 0">
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.67" diaginertia="0.003048 0.003048 0.002088"/>
                  <geom fromto="0 0 0 0.088 0 0" size="0.05"/>
                  <body name="link7" pos="0.088 0 0" quat="0.70710678 0.70710678 0 0">
                    <joint name="joint7" range="-2.8973 2.8973"/>
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.74" diaginertia="0.0009127 0.0009127 0.000592"/>
                    <geom fromto="0 0 0 0 0 0.1" size="0.04"/>
                    <body name="tool" pos="0 0 0.107">
                      <site name="tool_ft" size="0.01"/>
                      <inertial pos="0 0 0.05" mass="0.05" diaginertia="4.2e-5 4.2e-5 1e-6"/>
                      <geom name="probe" fromto="0 0 0 0 0 0.1" size="0.004" mass="0"/>
                      <geom name="tip" type="sphere" pos="0 0 0.1" size="0.005" mass="0"/>
                      <site name="tool_tip" pos="0 0 0.1" size="0.002"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <pair geom1="tip" geom2="wall" condim="1" solref="0.004 1"/>
  </contact>
  <sensor>
    <force name="tool_ft" site="tool_ft"/>
    <torque name="tool_ft_torque" site="tool_ft"/>
  </sensor>
  <keyframe>
    <key name="home" qpos="0 -0.78539816 0 -2.35619449 0 1.57079633 0.78539816"/>
  </keyframe>
</mujoco>
