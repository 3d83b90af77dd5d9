<mujoco model="hostile">
  <worldbody>
    <body name="base" pos="0 0 0">
      <body name="arm" pos="0 0 0.1">
        <joint name="shoulder" axis="0 1 0" range="-1 1"/>
        <inertial pos="0 0 0" mass="nan" diaginertia="0.01 0.01 0.01"/>
      </body>
    </body>
  </worldbody>
</mujoco>
