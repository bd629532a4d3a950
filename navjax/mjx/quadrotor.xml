<!-- A 1 kg quadrotor in X configuration for navjax's rigid-body backend: one body with
     physical inertia on a free joint, four rotors as thrust actuators at the arm tips,
     each with the reaction torque about the body's z axis of a propeller spinning one
     way or the other. No contacts: the obstacles stay navjax's analytic scene. -->
<mujoco model="navjax-quadrotor">
  <option timestep="0.005" gravity="0 0 -9.81" integrator="Euler" jacobian="sparse">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="quad" pos="0 0 1">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.0082 0.0082 0.0149"/>
      <geom type="box" size="0.06 0.06 0.02" contype="0" conaffinity="0"/>
      <geom type="capsule" fromto="-0.12 -0.12 0 0.12 0.12 0" size="0.01" contype="0" conaffinity="0"/>
      <geom type="capsule" fromto="-0.12 0.12 0 0.12 -0.12 0" size="0.01" contype="0" conaffinity="0"/>
      <site name="rotor0" pos="0.12 0.12 0.02"/>
      <site name="rotor1" pos="-0.12 0.12 0.02"/>
      <site name="rotor2" pos="-0.12 -0.12 0.02"/>
      <site name="rotor3" pos="0.12 -0.12 0.02"/>
    </body>
  </worldbody>
  <actuator>
    <!-- thrust (N) along the body's z axis; the sixth gear entry is the reaction torque
         per newton of thrust (N m / N), its sign the rotor's spin -->
    <motor name="rotor0" site="rotor0" gear="0 0 1 0 0 -0.016" ctrllimited="true" ctrlrange="0 6"/>
    <motor name="rotor1" site="rotor1" gear="0 0 1 0 0 0.016" ctrllimited="true" ctrlrange="0 6"/>
    <motor name="rotor2" site="rotor2" gear="0 0 1 0 0 -0.016" ctrllimited="true" ctrlrange="0 6"/>
    <motor name="rotor3" site="rotor3" gear="0 0 1 0 0 0.016" ctrllimited="true" ctrlrange="0 6"/>
  </actuator>
</mujoco>
