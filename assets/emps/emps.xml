<!-- EMPS: the electro-mechanical positioning axis of Janot, Gautier and Brunot (2019), a DC
     motor driving a ball screw, as one prismatic joint. Units: SI (m, kg, N).
     Parameter table with sources: README.md beside this file. -->
<mujoco model="emps">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>

  <!-- source: scripts/emps_timestep.py (README): the closed-loop replay of both EMPS
       runs with RK4 at 2e-4 s (5 steps per 1 kHz sample) gives every error within
       0.2 % (relative) of the 1e-5 s reference; Euler at 5e-4 s is 11 % off on the
       pulses run. A horizontal axis: no gravity; one body, no contacts. -->
  <option timestep="2e-4" integrator="RK4" solver="PGS" gravity="0 0 0">
    <flag contact="disable"/>
  </option>

  <default>
    <default class="axis">
      <!-- source: published IDIM-LS (EMPS README): Fv = 203.5034 N s/m, Fc = 20.3935 N.
           solreffriction = 2 x timestep, solimpfriction at MuJoCo's maximum impedance,
           as in the Ros-Drill model (creep under half the friction force: README). -->
      <joint type="slide" axis="1 0 0" damping="203.5034" frictionloss="20.3935"
             solreffriction="4e-4 1" solimpfriction="0.9999 0.9999 0.001 0.5 2"/>
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <worldbody>
    <body name="carriage" pos="0 0 0">
      <joint name="axis" class="axis"/>
      <!-- source: published IDIM-LS M = 95.1089 kg (apparent mass of motor, screw and load). -->
      <inertial pos="0 0 0" mass="95.1089" diaginertia="1 1 1"/>
      <geom class="axis" type="box" size="0.1 0.05 0.02" rgba="0.6 0.6 0.65 1"/>
    </body>
  </worldbody>

  <actuator>
    <!-- source: EMPS data files, gtau = 35.1507 N/V; the drive saturates at 10 V. -->
    <motor name="amplifier" joint="axis" gear="35.1507" ctrlrange="-10 10"/>
    <!-- source: published IDIM-LS offset -3.1648 N: the motor supplies it, so the joint
         sees +3.1648 N (an affine-bias actuator whose control does nothing). -->
    <general name="force_offset" joint="axis" gainprm="0" biastype="affine" biasprm="3.1648 0 0"/>
  </actuator>
</mujoco>
