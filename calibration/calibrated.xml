<mujoco model="rosdrill">
  <!-- Calibrated model written by `rosdrill calibrate`: the asset rosdrill
 with the values calibrated from /tmp/s22/clean-9.csv by rosdrill calibrate applied (MjSpec).
 Metric: relative error of the filtered torque (IDIM, parallel Butterworth/decimation filtering), 100 ||y - y_hat|| / ||y|| in percent, on 30 % of clean-9.csv in interleaved blocks (41 blocks of 50 ms); error before 20.09 %, after 20.09 %.
 Fitted and applied here: inertia, viscous_damping, coulomb_friction; drive gain 0.00642279673 from the run (not fitted).
 Values: {"inertia_kg_m2": 3.3813e-07, "viscous_Nm_s_per_rad": -0.000102614481, "coulomb_Nm": 0.00060385121, "offset_angle_rad": 0.000367987321}
 Effects beyond this MJCF, simulated as loop blocks by calibrated.toml beside it: none
 -->
  <compiler angle="radian" inertiafromgeom="false"/>

  <option timestep="2.5e-05" gravity="0 0 0" integrator="RK4" solver="PGS">
    <flag contact="disable" island="disable"/>
  </option>

  <default>
    <default class="drill">
      <joint solreffriction="5e-05" solimpfriction="0.9999 0.9999" damping="2e-05" frictionloss="0.0015"/>
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <worldbody>
    <body name="rotor">
      <inertial pos="0 0 0.00266519" mass="0.0152326" diaginertia="1.69245e-06 1.69245e-06 3.3813e-07"/>
      <joint name="drill" class="drill" damping="-0.000102614" frictionloss="0.000603851"/>
      <geom class="drill" size="0.0125 0.02" type="cylinder" rgba="0.3 0.3 0.35 1"/>
      <frame pos="0 0 0.035">
        <geom class="drill" size="0.004 0.0075" type="cylinder" rgba="0.7 0.7 0.75 1"/>
        <frame pos="0 0 0.033">
          <geom class="drill" size="0.0005 0.025" type="cylinder" rgba="0.8 0.9 1 0.5"/>
        </frame>
      </frame>
    </body>
  </worldbody>

  <actuator>
    <general name="amplifier" joint="drill" ctrlrange="-10 10" gear="0.0064228"/>
  </actuator>
</mujoco>
