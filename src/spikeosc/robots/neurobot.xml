<!--
Neurobot: the 3-DOF desktop arm of Menon et al., "Controlling Articulated Robots in Task-Space with
Spiking Silicon Neurons" (BioRob 2014), rebuilt so that its kinematics and gravity equal the paper's
Appendix exactly.

Controlled coordinates q = (q0, q1, q2): base yaw, upper-arm angle, and the forearm's ABSOLUTE
angle (the real robot drives the forearm from the base through a parallelogram). MuJoCo hinges are
relative, so the chain is q0 (about z), q1 (about y), elbow e = q2 - q1 (about y); the fixed tendon
`q2` has length q1 + e = q2 and carries motor 2 with its rotor inertia. Hence q = A qpos with
A = [[1,0,0],[0,1,0],[0,1,1]].

Kinematics (z up, shoulder at the origin): the upper arm (0.225 m) hangs along -z at q1 = 0 and the
forearm (0.35 m) points along +x at q2 = 0:
  r = 0.35 cos q2 - 0.225 sin q1,  x = r cos q0,  y = r sin q0,  z = -0.225 cos q1 - 0.35 sin q2.

Gravity (g = 9.81 m/s^2 along -z). Holding torque Gamma_g = -[0, 1.026 sin q1, 1.612 cos q2] N m
requires
  forearm:   m_f c_f g = 1.612             m_f = 0.5 kg, c_f = 0.328644... m ahead of the elbow
                                           (the tool holder and pen sit near the tip)
  upper arm: g (m_u c_u + m_f 0.225) = -1.026
                                           m_u = 1.2 kg, c_u = -0.180906... m, i.e. the assembly
                                           is counterweighted behind (above) the shoulder.
Centres of mass lie exactly on the link axes, so no other gravity terms appear.

Inertias are those of light aluminium links with a counterweight (principal moments about the
centre of mass, kg m^2). Rotor inertia of each EC60-flat motor, reflected 1:1 to its joint
(direct-drive convention of the paper's torque units): 2.0e-4 kg m^2 (rotor 1.2e-4 plus encoder
and hub). Friction, damping, motor non-linearity and sensing are added by spikeosc.sim.Plant, not
here, so this file is the ideal rigid-body robot.
-->
<mujoco model="neurobot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="implicitfast"/>

  <default>
    <geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/>
  </default>

  <worldbody>
    <light pos="0.3 -0.6 0.8" dir="-0.3 0.6 -0.8"/>
    <geom name="pedestal" type="cylinder" fromto="0 0 -0.40 0 0 -0.06" size="0.05" rgba="0.3 0.3 0.35 1"/>
    <body name="yaw" pos="0 0 0">
      <joint name="q0" type="hinge" axis="0 0 1" armature="0.0002"/>
      <inertial pos="0 0 0" mass="0.8" diaginertia="0.0020 0.0020 0.0030"/>
      <geom name="turntable" type="cylinder" fromto="0 0 -0.06 0 0 -0.03" size="0.06" rgba="0.25 0.25 0.3 1"/>
      <body name="upper_arm" pos="0 0 0">
        <joint name="q1" type="hinge" axis="0 1 0" armature="0.0002"/>
        <inertial pos="0 0 0.1809059633027523" mass="1.2" diaginertia="0.0120 0.0125 0.0008"/>
        <geom name="upper_link" type="capsule" fromto="0 0 0 0 0 -0.225" size="0.012"/>
        <geom name="counterweight" type="cylinder" fromto="0 -0.02 0.19 0 0.02 0.19" size="0.035" rgba="0.2 0.2 0.2 1"/>
        <geom name="counter_rod" type="capsule" fromto="0 0 0 0 0 0.19" size="0.008"/>
        <body name="forearm" pos="0 0 -0.225">
          <joint name="elbow" type="hinge" axis="0 1 0"/>
          <inertial pos="0.32864424057084607 0 0" mass="0.5" diaginertia="0.0002 0.0080 0.0080"/>
          <geom name="fore_link" type="capsule" fromto="0 0 0 0.35 0 0" size="0.010"/>
          <site name="ee" pos="0.35 0 0" size="0.008" rgba="0.9 0.2 0.2 1"/>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- Length q1 + e = q2: the forearm's absolute angle, driven from the base. -->
    <fixed name="q2" armature="0.0002">
      <joint joint="q1" coef="1"/>
      <joint joint="elbow" coef="1"/>
    </fixed>
  </tendon>

  <actuator>
    <motor name="m0" joint="q0" gear="1"/>
    <motor name="m1" joint="q1" gear="1"/>
    <motor name="m2" tendon="q2" gear="1"/>
  </actuator>
</mujoco>
