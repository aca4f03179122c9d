<!--
  A KR 6-class six-axis arm (1.6 m reach, 6 kg payload) for the simulated cell's rigid-body
  dynamics (sim.robot.model: mujoco, issue 18). Its kinematics are the cell's standard
  Denavit-Hartenberg table (robot.dh in config/sim-paper.yaml): body i+1 sits at (a_i, 0, d_i)
  turned by alpha_i about x in body i, whose hinge turns about its z axis (T_i = Rz(q_i) Tz(d_i)
  Tx(a_i) Rx(alpha_i)); the site "flange" is frame 6. MujocoArm.KinematicsAreTheCellsDhTable
  checks the two against each other.

  Masses and inertias: not a vendor's data set (KUKA does not publish link inertias). Each link
  is a beam or a housing of plausible mass for the class, its inertia that of a uniform solid of
  the link's dimensions about its centre of mass (I = m L^2 / 12 along a beam, m r^2 / 2 about its
  axis); the masses add up to about 165 kg moving (specification sheets of 6 kg arms of 1.6-1.8 m
  reach give 150-240 kg total with the base). The last body carries the tool and the camera
  (2.5 kg at 0.1 m beyond the flange). Joint damping, Coulomb friction (frictionloss) and rotor
  inertia reflected through the gear (armature) of the order an industrial gearbox has; the
  servo's torque limits are the servo's (config), not the model's.
-->
<mujoco model="kr6_class">
  <compiler angle="radian" autolimits="true"/>
  <!-- No geoms, no contacts: the constraints are the six joints' friction and limits. MuJoCo's
       defaults (500 constraints, 100 contacts) size each mjData's arena at 10 MB, zeroed at
       every set-up (profiled: a tenth of a run's set-up); these give 130 kB. -->
  <size njmax="50" nconmax="10"/>
  <option timestep="0.0005" gravity="0 0 -9.81" integrator="Euler"/>
  <default>
    <joint type="hinge" axis="0 0 1" limited="true"/>
  </default>
  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="j1" range="-3.22 3.22" damping="8" frictionloss="6" armature="2.5"/>
      <inertial pos="0.08 0 0.38" mass="62" diaginertia="3.6 3.9 2.4"/>
      <body name="link2" pos="0.260 0 0.675" quat="0.7071067811865476 -0.7071067811865476 0 0">
        <joint name="j2" range="-3.05 0.60" damping="8" frictionloss="6" armature="2.5"/>
        <inertial pos="0.34 0 0.04" mass="34" diaginertia="0.25 1.45 1.45"/>
        <body name="link3" pos="0.680 0 0" quat="1 0 0 0">
          <joint name="j3" range="-2.10 2.70" damping="6" frictionloss="4" armature="1.5"/>
          <inertial pos="-0.03 0.10 0" mass="38" diaginertia="0.75 0.35 0.75"/>
          <body name="link4" pos="-0.035 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
            <joint name="j4" range="-6.10 6.10" damping="1.5" frictionloss="1.2" armature="0.25"/>
            <inertial pos="0 0 0.42" mass="18" diaginertia="0.62 0.62 0.05"/>
            <body name="link5" pos="0 0 0.670" quat="0.7071067811865476 0.7071067811865476 0 0">
              <joint name="j5" range="-2.09 2.09" damping="1.0" frictionloss="0.8" armature="0.15"/>
              <inertial pos="0 0 0" mass="5" diaginertia="0.012 0.012 0.010"/>
              <body name="link6" pos="0 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
                <joint name="j6" range="-6.10 6.10" damping="0.5" frictionloss="0.4" armature="0.08"/>
                <inertial pos="0 0 0.19" mass="3.2" diaginertia="0.016 0.016 0.006"/>
                <site name="flange" pos="0 0 0.115"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
