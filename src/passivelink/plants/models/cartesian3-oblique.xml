<!-- passivelink: a 3-DOF Cartesian slave (a gantry stage: slide joints x, y, z) against an oblique
plane, the MuJoCo twin of the oblique-wall-200ms scenario's analytic wall.

The slave axes are joints "x", "y", "z" of one carriage body (qpos = the carriage position in world
axes [m]; the three axes are orthogonal, so the mass matrix is m I: no inertial coupling between
axes). Each axis carries the scenario's default slave device: mass 10 g, viscosity 10 N s/m (joint
damping). The tool is a massless sphere of radius 2 mm at the carriage origin, mounted through a
force sensor ("tool_ft", at site "tool_ft"), so the sensor reads the contact force as a rig's
force sensor between the carriage and a massless tool would (in the site frame; the plant rotates
it to world).

The wall is a plane (a half-space) whose normal into the wall is n = (cos 30 deg, sin 30 deg, 0):
the analytic wall of oblique-wall-200ms, which occupies n . (x - p) > 0 with p = (10 mm, 0, 0), a
Kelvin-Voigt wall of 2000 N/m and 2 N s/m along n. MuJoCo's plane occupies its local -z half-space,
so its z axis is -n; the sphere touches it when its centre is one radius short of the analytic
wall, so the plane passes through p + 2 mm n = (11.732051 mm, 1 mm, 0). (xyaxes: local x =
(sin 30, -cos 30, 0), local y = (0, 0, 1), hence local z = x cross y = -n.)

Matched contact: with a direct solref (-k_ref, -b_ref) and the smallest impedance (solimp
d = 1e-4), the contact force along the normal is s (k_ref r + b_ref v); MuJoCo takes s from the
carriage's inverse weight (three slides of one body: s = m (1 - 2e-4)). plants/mujoco.kelvin_voigt_solref
measures s on the model by a probe along the contact normal and computes the solref below;
tests/test_mujoco_cartesian.py checks this file against it, and the sensed force against the
analytic wall's k penetration along the normal. condim 1: frictionless, as the analytic wall.
-->
<mujoco model="cartesian3-oblique">
  <option timestep="0.0001" integrator="implicitfast" gravity="0 0 0"/>
  <worldbody>
    <geom name="wall" type="plane" size="0.05 0.05 0.005" pos="0.011732050807568877 0.001 0"
          xyaxes="0.5 -0.8660254037844387 0 0 0 1" contype="0" conaffinity="0"/>
    <body name="carriage">
      <joint name="x" type="slide" axis="1 0 0" damping="10"/>
      <joint name="y" type="slide" axis="0 1 0" damping="10"/>
      <joint name="z" type="slide" axis="0 0 1" damping="10"/>
      <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
      <body name="tool">
        <site name="tool_ft" pos="0 0 0" size="0.001"/>
        <geom name="tip" type="sphere" size="0.002" mass="0" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <pair geom1="tip" geom2="wall" condim="1" solref="-200000 -200" solimp="0.0001 0.0001 0.001 0.5 2"/>
  </contact>
  <sensor>
    <force name="tool_ft" site="tool_ft"/>
  </sensor>
</mujoco>
