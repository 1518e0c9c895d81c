<!--
  Unitree Go1, written for go1-stl from public description data (Unitree's URDF values as
  summarised in DESIGN.md). The robot alone: one top-level body, so Pinocchio's MJCF reader
  sees all of it. Scenes include this file.

  Units: SI, angles in radians. Joint order (Unitree): FR, FL, RR, RL x (hip, thigh, calf).
  Actuation: position actuators = joint PD law  tau = kp (q_des - q) - kv dq, clamped to the
  torque limit. Armature = rotor inertia 0.000111842 x gear^2 (gear 6 hip/thigh, 9 calf).
  Collision: primitives only (trunk box, thigh/calf capsules, foot spheres); robot geoms collide
  with the ground only (contype 0 / conaffinity 1; ground geoms use contype 1 / conaffinity 0).
-->
<mujoco model="go1">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="go1">
      <geom contype="0" conaffinity="1" condim="3" friction="0.8 0.02 0.01" group="1"/>
      <joint damping="0.1" frictionloss="0.1"/>
      <default class="hip">
        <joint axis="1 0 0" range="-0.863 0.863" armature="0.004026"/>
        <position kp="40" kv="1.0" forcerange="-23.7 23.7"/>
      </default>
      <default class="thigh">
        <joint axis="0 1 0" range="-0.686 4.501" armature="0.004026"/>
        <position kp="40" kv="1.0" forcerange="-23.7 23.7"/>
      </default>
      <default class="calf">
        <joint axis="0 1 0" range="-2.818 -0.888" armature="0.009059"/>
        <position kp="40" kv="1.0" forcerange="-35.55 35.55"/>
      </default>
      <default class="thigh_geom">
        <geom type="capsule" size="0.0245" fromto="0 0 0 0 0 -0.16" rgba="0.25 0.25 0.28 1"/>
      </default>
      <default class="calf_geom">
        <geom type="capsule" size="0.012" fromto="0 0 0 0 0 -0.19" rgba="0.4 0.4 0.42 1"/>
      </default>
      <default class="foot_geom">
        <geom type="sphere" size="0.023" priority="1" friction="0.8 0.02 0.01" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" pos="0 0 0.279" childclass="go1">
      <freejoint name="root"/>
      <inertial pos="0.0223 0.002 -0.0005" mass="5.204" diaginertia="0.0168 0.0656 0.0717"/>
      <geom name="trunk" type="box" size="0.1881 0.04675 0.057" rgba="0.85 0.85 0.88 1"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <site name="corner_FR" pos="0.1881 -0.04675 0" size="0.008" rgba="1 0 0 1"/>
      <site name="corner_FL" pos="0.1881 0.04675 0" size="0.008" rgba="1 0 0 1"/>
      <site name="corner_RR" pos="-0.1881 -0.04675 0" size="0.008" rgba="1 0 0 1"/>
      <site name="corner_RL" pos="-0.1881 0.04675 0" size="0.008" rgba="1 0 0 1"/>

      <body name="FR_hip" pos="0.1881 -0.04675 0">
        <!-- hip mass includes its rotor (0.591 + 0.089) -->
        <inertial pos="-0.0057 -0.0088 0" mass="0.680" diaginertia="0.00033 0.00062 0.00040"/>
        <joint name="FR_hip_joint" class="hip"/>
        <body name="FR_thigh" pos="0 -0.08 0">
          <!-- thigh mass includes the knee rotor (0.92 + 0.089) -->
          <inertial pos="-0.0033 0.0181 -0.0335" mass="1.009" diaginertia="0.00443 0.00449 0.00074"/>
          <joint name="FR_thigh_joint" class="thigh"/>
          <geom name="FR_thigh" class="thigh_geom"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.0062 0.0014 -0.1167" mass="0.136" diaginertia="0.00109 0.00110 0.000023"/>
            <joint name="FR_calf_joint" class="calf"/>
            <geom name="FR_calf" class="calf_geom"/>
            <body name="FR_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.06" diaginertia="9.6e-6 9.6e-6 9.6e-6"/>
              <geom name="FR_foot" class="foot_geom"/>
              <site name="FR_foot" pos="0 0 0" size="0.01"/>
            </body>
          </body>
        </body>
      </body>

      <body name="FL_hip" pos="0.1881 0.04675 0">
        <inertial pos="-0.0057 0.0088 0" mass="0.680" diaginertia="0.00033 0.00062 0.00040"/>
        <joint name="FL_hip_joint" class="hip"/>
        <body name="FL_thigh" pos="0 0.08 0">
          <inertial pos="-0.0033 -0.0181 -0.0335" mass="1.009" diaginertia="0.00443 0.00449 0.00074"/>
          <joint name="FL_thigh_joint" class="thigh"/>
          <geom name="FL_thigh" class="thigh_geom"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.0062 -0.0014 -0.1167" mass="0.136" diaginertia="0.00109 0.00110 0.000023"/>
            <joint name="FL_calf_joint" class="calf"/>
            <geom name="FL_calf" class="calf_geom"/>
            <body name="FL_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.06" diaginertia="9.6e-6 9.6e-6 9.6e-6"/>
              <geom name="FL_foot" class="foot_geom"/>
              <site name="FL_foot" pos="0 0 0" size="0.01"/>
            </body>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.1881 -0.04675 0">
        <inertial pos="0.0057 -0.0088 0" mass="0.680" diaginertia="0.00033 0.00062 0.00040"/>
        <joint name="RR_hip_joint" class="hip"/>
        <body name="RR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.0033 0.0181 -0.0335" mass="1.009" diaginertia="0.00443 0.00449 0.00074"/>
          <joint name="RR_thigh_joint" class="thigh"/>
          <geom name="RR_thigh" class="thigh_geom"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.0062 0.0014 -0.1167" mass="0.136" diaginertia="0.00109 0.00110 0.000023"/>
            <joint name="RR_calf_joint" class="calf"/>
            <geom name="RR_calf" class="calf_geom"/>
            <body name="RR_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.06" diaginertia="9.6e-6 9.6e-6 9.6e-6"/>
              <geom name="RR_foot" class="foot_geom"/>
              <site name="RR_foot" pos="0 0 0" size="0.01"/>
            </body>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.1881 0.04675 0">
        <inertial pos="0.0057 0.0088 0" mass="0.680" diaginertia="0.00033 0.00062 0.00040"/>
        <joint name="RL_hip_joint" class="hip"/>
        <body name="RL_thigh" pos="0 0.08 0">
          <inertial pos="-0.0033 -0.0181 -0.0335" mass="1.009" diaginertia="0.00443 0.00449 0.00074"/>
          <joint name="RL_thigh_joint" class="thigh"/>
          <geom name="RL_thigh" class="thigh_geom"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.0062 -0.0014 -0.1167" mass="0.136" diaginertia="0.00109 0.00110 0.000023"/>
            <joint name="RL_calf_joint" class="calf"/>
            <geom name="RL_calf" class="calf_geom"/>
            <body name="RL_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.06" diaginertia="9.6e-6 9.6e-6 9.6e-6"/>
              <geom name="RL_foot" class="foot_geom"/>
              <site name="RL_foot" pos="0 0 0" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="FR_hip" joint="FR_hip_joint" class="hip"/>
    <position name="FR_thigh" joint="FR_thigh_joint" class="thigh"/>
    <position name="FR_calf" joint="FR_calf_joint" class="calf"/>
    <position name="FL_hip" joint="FL_hip_joint" class="hip"/>
    <position name="FL_thigh" joint="FL_thigh_joint" class="thigh"/>
    <position name="FL_calf" joint="FL_calf_joint" class="calf"/>
    <position name="RR_hip" joint="RR_hip_joint" class="hip"/>
    <position name="RR_thigh" joint="RR_thigh_joint" class="thigh"/>
    <position name="RR_calf" joint="RR_calf_joint" class="calf"/>
    <position name="RL_hip" joint="RL_hip_joint" class="hip"/>
    <position name="RL_thigh" joint="RL_thigh_joint" class="thigh"/>
    <position name="RL_calf" joint="RL_calf_joint" class="calf"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accelerometer" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <key name="home"
         qpos="0 0 0.279 1 0 0 0
               -0.1 0.9 -1.8  0.1 0.9 -1.8  -0.1 0.9 -1.8  0.1 0.9 -1.8"
         ctrl="-0.1 0.9 -1.8  0.1 0.9 -1.8  -0.1 0.9 -1.8  0.1 0.9 -1.8"/>
  </keyframe>
</mujoco>
