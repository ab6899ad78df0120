<!-- passivelink: a 1-DOF slave, a carriage on a slide joint along x, against a wall at x = 10 mm.

The slave axis is joint "x" (qpos = carriage position [m]); the carriage carries the scenario's
default slave device: mass 10 g, viscosity 10 N s/m (joint damping). The tool is a massless
sphere of radius 2 mm at the carriage origin, mounted through a force sensor ("tool_ft", at site
"tool_ft"), so the sensor reads the contact force exactly as a rig's force sensor between the
carriage and a massless tool would.

The wall is matched to the analytic Kelvin-Voigt wall of the wall-contact scenario (2000 N/m,
2 N s/m at x = 10 mm). With a direct solref (-k_ref, -b_ref) and the smallest impedance MuJoCo
allows (solimp d = 1e-4, which leaves the unconstrained acceleration out of the constraint force
to 1e-4), the contact force is s (k_ref r + b_ref v): a spring-damper whose scale s [kg] MuJoCo
takes from the tool body's inverse weight and the impedance (measured here: s = 0.029994 kg,
i.e. 1 / invweight0 = 3 m = 0.03 kg times 1 - 2e-4). Hence solref = (-2000 / s, -2 / s). plants/mujoco.kelvin_voigt_solref measures s on the model and
computes these numbers; tests/test_mujoco_plant.py checks this file against it, and the wall's
static stiffness and damping against 2000 N/m and 2 N s/m.
The wall face is at x = 10 mm + the tool radius (the sphere's centre is at the carriage origin).
-->
<mujoco model="slide-wall">
  <option timestep="0.0001" integrator="implicitfast" gravity="0 0 0"/>
  <worldbody>
    <geom name="wall" type="box" size="0.01 0.05 0.05" pos="0.022 0 0" contype="0" conaffinity="0"/>
    <body name="carriage">
      <joint name="x" type="slide" axis="1 0 0" damping="10"/>
      <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
      <body name="tool">
        <site name="tool_ft" pos="0 0 0" size="0.001"/>
        <geom name="tip" type="sphere" size="0.002" mass="0" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <pair geom1="tip" geom2="wall" condim="1" solref="-66680 -66.68" solimp="0.0001 0.0001 0.001 0.5 2"/>
  </contact>
  <sensor>
    <force name="tool_ft" site="tool_ft"/>
  </sensor>
</mujoco>
