"""Small MuJoCo hand models for the grasp tests."""

# a palm with two fingers; one body carries two joints (a universal knuckle) and offsets are rotated
TREE = """
<mujoco>
  <compiler angle="radian"/>
  <worldbody>
    <body name="palm" pos="0.1 -0.2 0.3" quat="0.9 0.1 0.3 0.2">
      <geom type="box" size="0.04 0.05 0.01"/>
      <body name="f1_base" pos="0.03 0.04 0.01" quat="0.8 0.2 0.0 0.1">
        <joint name="f1_abd" axis="0 0 1" pos="0 0 0.005" range="-0.5 0.5"/>
        <joint name="f1_mcp" axis="0 1 0" range="-0.2 1.6"/>
        <geom type="capsule" fromto="0 0 0 0.05 0 0" size="0.01"/>
        <body name="f1_mid" pos="0.05 0 0">
          <joint name="f1_pip" axis="0 1 0" pos="0.002 0 0" range="0 1.7"/>
          <geom type="capsule" fromto="0 0 0 0.035 0 0" size="0.009"/>
          <body name="f1_tip" pos="0.035 0 0" quat="0.96 0 0.28 0">
            <joint name="f1_dip" axis="0.2 1 0.1" range="0 1.5" ref="0.3"/>
            <geom type="sphere" size="0.01" pos="0.02 0 0"/>
          </body>
        </body>
      </body>
      <body name="thumb" pos="-0.02 -0.04 0" euler="0.3 0.4 0.5">
        <joint name="th_rot" axis="1 0 0" range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 0.04 0 0" size="0.011"/>
        <body name="thumb_tip" pos="0.04 0 0">
          <joint name="th_flex" axis="0 0 1" range="0 1.2"/>
          <geom type="sphere" size="0.01" pos="0.02 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""
