<!-- Go1 on an inclined plane through the origin, uphill towards +x. The slope angle is set by
     robots.go1.load_scene("ramp", slope_deg=...); the file's own value is 30 degrees
     (the plane is rotated about y by -30 deg = -0.5236 rad). -->
<mujoco model="go1_ramp">
  <include file="go1.xml"/>
  <option timestep="0.005" integrator="implicitfast" cone="elliptic" impratio="100"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.3 0.3 0.2" rgb2="0.2 0.2 0.1" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" size="0 0 0.05" euler="0 -0.5235987755982988 0" material="grid" contype="1" conaffinity="0" condim="3" friction="1.0 0.005 0.0001"/>
  </worldbody>
</mujoco>
