<!-- Ros-Drill: DC motor rotor, pipette holder and glass micropipette on one hinge.
     Units: SI, radians. Parameter table with sources: README.md beside this file. -->
<mujoco model="rosdrill">
  <!-- fusestatic: rotor, holder and pipette have no joints between them, so MuJoCo merges
       them into one body at compile time (the joint inertia is their sum); about 30 %
       less work per step, the same for the single and the batched model. -->
  <compiler angle="radian" autolimits="true" inertiafromgeom="false" fusestatic="true"/>

  <!-- source: model README, "Integrator, timestep, solver" (scripts/timestep_study.py).
       RK4 at 2.5e-5 s, 2 physics steps per 20 kHz control period: the largest step that
       passes every accuracy check against the exact held-input solutions, friction on
       (500 Hz stroke -0.37 %, limit 0.5 %; 5e-5 s gives -0.66 %). PGS solves each
       one-row friction row exactly in one sweep, and is what the batched model (N
       rotors) uses too, so scalar and batched runs perform the same arithmetic. Island
       discovery is off: the rows are independent anyway, the result is bit for bit the
       same, and a step costs 24 % less at N = 500. Gravity and contacts play no part in
       a 1-DOF drill. -->
  <option timestep="2.5e-5" integrator="RK4" solver="PGS" gravity="0 0 0">
    <flag contact="disable" island="disable"/>
  </option>

  <default>
    <default class="drill">
      <!-- source: model README, "Friction". damping: viscous, assumed.
           frictionloss: Coulomb, RE-25 class brush and bearing friction plus holder.
           solreffriction time constant = 2 x timestep (the smallest MuJoCo allows) and
           solimpfriction at MuJoCo's maximum impedance 0.9999: creep under half the
           friction torque moves the rotor 2.4e-4 of an encoder step in 0.24 s, instead
           of ~0.65 rad/s with the defaults. -->
      <joint type="hinge" axis="0 0 1" damping="2e-5" frictionloss="1.5e-3"
             solreffriction="5e-5 1" solimpfriction="0.9999 0.9999 0.001 0.5 2"/>
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <worldbody>
    <body name="rotor" pos="0 0 0">
      <joint name="drill" class="drill"/>
      <!-- source: datasheet class (Maxon RE 25 rotor inertia 10.8 g cm^2), rounded. -->
      <inertial pos="0 0 0" mass="0.05" diaginertia="1.0e-6 1.0e-6 1.0e-6"/>
      <geom class="drill" type="cylinder" size="0.0125 0.02" rgba="0.3 0.3 0.35 1"/>
      <body name="holder" pos="0 0 0.035">
        <!-- source: assumed, aluminium collet 8 mm diameter, 15 mm long. -->
        <inertial pos="0 0 0" mass="0.004" diaginertia="2.0e-7 2.0e-7 2.0e-7"/>
        <geom class="drill" type="cylinder" size="0.004 0.0075" rgba="0.7 0.7 0.75 1"/>
        <body name="pipette" pos="0 0 0.033">
          <!-- source: assumed, borosilicate capillary 1.0/0.58 mm, 50 mm long, 0.06 g:
               J = m (ro^2 + ri^2) / 2. -->
          <inertial pos="0 0 0" mass="6e-5" diaginertia="1.3e-8 1.3e-8 1.0e-11"/>
          <geom class="drill" type="cylinder" size="0.0005 0.025" rgba="0.8 0.9 1 0.5"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- source: assumed current amplifier 0.5 A/V times RE-25 class torque constant
         24 mNm/A: torque = 0.012 N m/V x command. Amplifier range +-10 V. -->
    <motor name="amplifier" joint="drill" gear="0.012" ctrlrange="-10 10"/>
  </actuator>
</mujoco>
