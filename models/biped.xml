<!--
  Full-body 3-D biped for HLIP-style walking (30.6 kg, legs 22% of the mass, point-ish feet with 4 corner contacts each).

  Conventions (all body frames are aligned with the pelvis at qpos0 = straight legs):
    x forward, y left, z up; angles in radians.
    hip_yaw about z, hip_roll about x, hip_pitch about y, knee about y, ankle_pitch about y, ankle_roll about x.
    Right-hand rule about those axes: positive hip_pitch swings the leg backward (flexion is negative),
    positive knee is flexion, positive ankle_pitch points the toes down, positive hip_roll moves the foot
    to +y (abduction for the left leg, adduction for the right), positive ankle_roll tilts the sole to face -y.
  Geometry: hip roll/pitch centre 0.08 m below the pelvis origin and 0.10 m to the side,
    thigh 0.36 m, shin 0.36 m, ankle joint 0.05 m above the sole, foot 0.20 x 0.10 m.
  Keyframe `stand`: knees 91.1 deg flexed, hip_pitch = ankle_pitch = -45.5 deg (feet flat,
    torso upright, ankles straight below the hips), pelvis origin 0.6343 m above the ground (COM at 0.62 m).
  Contacts: only the foot corner spheres collide (contype 0 / conaffinity 1) and only with the floor
    (contype 1); every other robot geom is visual (contype = conaffinity = 0), so legs never collide.
  Mass properties are explicit <inertial> elements (compiler inertiafromgeom="false"), from box/cylinder
    formulas for the drawn shapes; models/__init__.py scales the leg bodies' mass and inertia.
-->
<mujoco model="biped">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <joint type="hinge" limited="true" damping="0.5" armature="0.02"/>
    <geom contype="0" conaffinity="0"/>
    <default class="hip_yaw"><joint axis="0 0 1"/></default>
    <default class="hip_roll"><joint axis="1 0 0"/></default>
    <default class="hip_pitch"><joint axis="0 1 0" range="-2.0 0.7" armature="0.03"/></default>
    <default class="knee"><joint axis="0 1 0" range="-0.05 2.4" armature="0.03"/></default>
    <default class="ankle_pitch"><joint axis="0 1 0" range="-1.0 0.8"/></default>
    <default class="ankle_roll"><joint axis="1 0 0" range="-0.5 0.5"/></default>
    <default class="visual"><geom contype="0" conaffinity="0" group="1"/></default>
    <default class="foot_corner">
      <geom type="sphere" size="0.01" contype="0" conaffinity="1" condim="3" friction="1.0 0.005 0.0001"
            solref="0.01 1" solimp="0.9 0.95 0.001" group="3" rgba="0.9 0.1 0.1 1"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" contype="1" conaffinity="1" condim="3" friction="1.0 0.005 0.0001"
          solref="0.01 1" solimp="0.9 0.95 0.001" rgba="0.8 0.8 0.8 1"/>
    <body name="pelvis" pos="0 0 0.63431">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="14" diaginertia="0.103133 0.0415333 0.121333"/>
      <geom name="pelvis_visual" class="visual" type="box" size="0.08 0.14 0.05" rgba="0.35 0.35 0.4 1"/>
      <site name="pelvis" pos="0 0 0" size="0.02" rgba="0 1 0 1"/>
      <body name="torso" pos="0 0 0.1500">
        <inertial pos="0 0 0" mass="10" diaginertia="0.123 0.0693334 0.0963334"/>
        <geom name="torso_visual" class="visual" type="box" size="0.08 0.15 0.115" pos="0 0 0.025" rgba="0.55 0.55 0.6 1"/>
        <geom name="head_visual" class="visual" type="sphere" size="0.06" pos="0 0 0.19" rgba="0.55 0.55 0.6 1"/>
        <site name="torso" pos="0 0 0" size="0.02" rgba="0 1 0 1"/>
      </body>
    <body name="l_hip_yaw_link" pos="0 0.1000 -0.0300">
      <inertial pos="0 0 -0.025" mass="0.24" diaginertia="0.000146 0.000146 0.000192"/>
      <joint name="l_hip_yaw" class="hip_yaw" range="-0.6 0.6"/>
      <geom class="visual" type="cylinder" size="0.04 0.025" pos="0 0 -0.025" rgba="0.3 0.3 0.35 1"/>
      <body name="l_hip_roll_link" pos="0 0 -0.0500">
        <inertial pos="0 0 0" mass="0.24" diaginertia="0.000192 0.000224 0.000224"/>
        <joint name="l_hip_roll" class="hip_roll" range="-0.4 0.6"/>
        <geom class="visual" type="cylinder" size="0.04 0.04" quat="0.7071068 0 0.7071068 0" rgba="0.3 0.3 0.35 1"/>
        <body name="l_thigh">
          <inertial pos="0 0 -0.156" mass="1.5" diaginertia="0.0169594 0.0169594 0.00151875"/>
          <joint name="l_hip_pitch" class="hip_pitch"/>
          <geom class="visual" type="capsule" size="0.045" fromto="0 0 0 0 0 -0.3600" rgba="0.2 0.45 0.8 1"/>
          <body name="l_shin" pos="0 0 -0.3600">
            <inertial pos="0 0 -0.144" mass="0.9" diaginertia="0.00999564 0.00999564 0.00055125"/>
            <joint name="l_knee" class="knee"/>
            <geom class="visual" type="capsule" size="0.035" fromto="0 0 0 0 0 -0.3600" rgba="0.25 0.55 0.9 1"/>
            <body name="l_ankle_link" pos="0 0 -0.3600">
              <inertial pos="0 0 0" mass="0.06" diaginertia="2.1875e-05 1.875e-05 2.1875e-05"/>
              <joint name="l_ankle_pitch" class="ankle_pitch"/>
              <geom class="visual" type="cylinder" size="0.025 0.025" quat="0.7071068 0.7071068 0 0" rgba="0.3 0.3 0.35 1"/>
              <body name="l_foot">
                <inertial pos="0.0140 0 -0.0325" mass="0.36" diaginertia="0.00033675 0.00123675 0.0015"/>
                <joint name="l_ankle_roll" class="ankle_roll"/>
                <geom name="l_foot_visual" class="visual" type="box" size="0.1 0.05 0.0175" pos="0.0140 0 -0.0325" rgba="0.2 0.2 0.2 1"/>
              <geom name="l_foot_c0" class="foot_corner" pos="0.1090 0.0450 -0.0400"/>
              <geom name="l_foot_c1" class="foot_corner" pos="0.1090 -0.0450 -0.0400"/>
              <geom name="l_foot_c2" class="foot_corner" pos="-0.0810 0.0450 -0.0400"/>
              <geom name="l_foot_c3" class="foot_corner" pos="-0.0810 -0.0450 -0.0400"/>
                <site name="l_foot" pos="0.0140 0 -0.0500" size="0.01" rgba="1 1 0 1"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="r_hip_yaw_link" pos="0 -0.1000 -0.0300">
      <inertial pos="0 0 -0.025" mass="0.24" diaginertia="0.000146 0.000146 0.000192"/>
      <joint name="r_hip_yaw" class="hip_yaw" range="-0.6 0.6"/>
      <geom class="visual" type="cylinder" size="0.04 0.025" pos="0 0 -0.025" rgba="0.3 0.3 0.35 1"/>
      <body name="r_hip_roll_link" pos="0 0 -0.0500">
        <inertial pos="0 0 0" mass="0.24" diaginertia="0.000192 0.000224 0.000224"/>
        <joint name="r_hip_roll" class="hip_roll" range="-0.6 0.4"/>
        <geom class="visual" type="cylinder" size="0.04 0.04" quat="0.7071068 0 0.7071068 0" rgba="0.3 0.3 0.35 1"/>
        <body name="r_thigh">
          <inertial pos="0 0 -0.156" mass="1.5" diaginertia="0.0169594 0.0169594 0.00151875"/>
          <joint name="r_hip_pitch" class="hip_pitch"/>
          <geom class="visual" type="capsule" size="0.045" fromto="0 0 0 0 0 -0.3600" rgba="0.8 0.45 0.2 1"/>
          <body name="r_shin" pos="0 0 -0.3600">
            <inertial pos="0 0 -0.144" mass="0.9" diaginertia="0.00999564 0.00999564 0.00055125"/>
            <joint name="r_knee" class="knee"/>
            <geom class="visual" type="capsule" size="0.035" fromto="0 0 0 0 0 -0.3600" rgba="0.9 0.55 0.25 1"/>
            <body name="r_ankle_link" pos="0 0 -0.3600">
              <inertial pos="0 0 0" mass="0.06" diaginertia="2.1875e-05 1.875e-05 2.1875e-05"/>
              <joint name="r_ankle_pitch" class="ankle_pitch"/>
              <geom class="visual" type="cylinder" size="0.025 0.025" quat="0.7071068 0.7071068 0 0" rgba="0.3 0.3 0.35 1"/>
              <body name="r_foot">
                <inertial pos="0.0140 0 -0.0325" mass="0.36" diaginertia="0.00033675 0.00123675 0.0015"/>
                <joint name="r_ankle_roll" class="ankle_roll"/>
                <geom name="r_foot_visual" class="visual" type="box" size="0.1 0.05 0.0175" pos="0.0140 0 -0.0325" rgba="0.2 0.2 0.2 1"/>
              <geom name="r_foot_c0" class="foot_corner" pos="0.1090 0.0450 -0.0400"/>
              <geom name="r_foot_c1" class="foot_corner" pos="0.1090 -0.0450 -0.0400"/>
              <geom name="r_foot_c2" class="foot_corner" pos="-0.0810 0.0450 -0.0400"/>
              <geom name="r_foot_c3" class="foot_corner" pos="-0.0810 -0.0450 -0.0400"/>
                <site name="r_foot" pos="0.0140 0 -0.0500" size="0.01" rgba="1 1 0 1"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="l_hip_yaw" joint="l_hip_yaw" gear="1" ctrllimited="true" ctrlrange="-80 80"/>
    <motor name="l_hip_roll" joint="l_hip_roll" gear="1" ctrllimited="true" ctrlrange="-80 80"/>
    <motor name="l_hip_pitch" joint="l_hip_pitch" gear="1" ctrllimited="true" ctrlrange="-150 150"/>
    <motor name="l_knee" joint="l_knee" gear="1" ctrllimited="true" ctrlrange="-150 150"/>
    <motor name="l_ankle_pitch" joint="l_ankle_pitch" gear="1" ctrllimited="true" ctrlrange="-60 60"/>
    <motor name="l_ankle_roll" joint="l_ankle_roll" gear="1" ctrllimited="true" ctrlrange="-40 40"/>
    <motor name="r_hip_yaw" joint="r_hip_yaw" gear="1" ctrllimited="true" ctrlrange="-80 80"/>
    <motor name="r_hip_roll" joint="r_hip_roll" gear="1" ctrllimited="true" ctrlrange="-80 80"/>
    <motor name="r_hip_pitch" joint="r_hip_pitch" gear="1" ctrllimited="true" ctrlrange="-150 150"/>
    <motor name="r_knee" joint="r_knee" gear="1" ctrllimited="true" ctrlrange="-150 150"/>
    <motor name="r_ankle_pitch" joint="r_ankle_pitch" gear="1" ctrllimited="true" ctrlrange="-60 60"/>
    <motor name="r_ankle_roll" joint="r_ankle_roll" gear="1" ctrllimited="true" ctrlrange="-40 40"/>
  </actuator>

  <sensor>
    <subtreecom name="com_pos" body="pelvis"/>
    <subtreelinvel name="com_vel" body="pelvis"/>
  </sensor>

  <keyframe>
    <key name="stand" qpos="0.000000 0.000000 0.633930 1.000000 0.000000 0.000000 0.000000 0.000000 0.000000 -0.794788 1.589576 -0.794788 0.000000 0.000000 0.000000 -0.794788 1.589576 -0.794788 0.000000" ctrl="0 0 0 0 0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
