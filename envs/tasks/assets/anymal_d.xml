<!--
  ANYmal D as a MuJoCo model for the "anymal" task of this package (envs/anymal.py).

  Authored from the figures of ANYbotics' ANYmal D description (anymal_d_simple_description, anymal.urdf):
  the URDF's links that are joined by fixed joints are lumped into one body per moving part (base, and per
  leg HIP, THIGH, SHANK), with the composite mass, centre of mass and inertia (parallel-axis theorem) of
  their URDF inertials; the FOOT link is kept as a welded child body of the SHANK, as Isaac Lab keeps it,
  so that foot contacts can be told from shank contacts. Body frames are the URDF frames of the revolute
  joints' child links, so joint axes and limits are the URDF's, unchanged. The inspection payload's pan and
  tilt joints are locked at zero (lumped into the base). Collision geometry is the URDF's collision
  primitives (boxes, cylinders, spheres); no meshes. tests/envs/test_anymal.py recomputes every figure from
  the URDF and checks this file against it.

  Simulation: 200 Hz physics (timestep 0.005 s), pyramidal friction cone, condim 3, robot geoms collide
  with the floor only. Actuation: one position actuator per joint, a PD law
  tau = clip(kp (q_target - q) - kd qdot, -80, 80) N m, kp = 300 N m/rad, kd = 6 N m s/rad (the reasons in
  envs/anymal.py). Joint damping, friction and armature are zero, as in the URDF.

  The URDF's licence (BSD-3-Clause), whose notice this derived model carries:

  Copyright 2023, ANYbotics AG.

  Redistribution and use in source and binary forms, with or without modification, are permitted provided
  that the following conditions are met:

  1. Redistributions of source code must retain the above copyright notice, this list of conditions and the
     following disclaimer.
  2. Redistributions in binary form must reproduce the above copyright notice, this list of conditions and
     the following disclaimer in the documentation and/or other materials provided with the distribution.
  3. Neither the name of the copyright holder nor the names of its contributors may be used to endorse or
     promote products derived from this software without specific prior written permission.

  THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS "AS IS" AND ANY EXPRESS OR IMPLIED
  WARRANTIES, INCLUDING, BUT NOT LIMITED TO, THE IMPLIED WARRANTIES OF MERCHANTABILITY AND FITNESS FOR A
  PARTICULAR PURPOSE ARE DISCLAIMED. IN NO EVENT SHALL THE COPYRIGHT HOLDER OR CONTRIBUTORS BE LIABLE FOR
  ANY DIRECT, INDIRECT, INCIDENTAL, SPECIAL, EXEMPLARY, OR CONSEQUENTIAL DAMAGES (INCLUDING, BUT NOT LIMITED
  TO, PROCUREMENT OF SUBSTITUTE GOODS OR SERVICES; LOSS OF USE, DATA, OR PROFITS; OR BUSINESS INTERRUPTION)
  HOWEVER CAUSED AND ON ANY THEORY OF LIABILITY, WHETHER IN CONTRACT, STRICT LIABILITY, OR TORT (INCLUDING
  NEGLIGENCE OR OTHERWISE) ARISING IN ANY WAY OUT OF THE USE OF THIS SOFTWARE, EVEN IF ADVISED OF THE
  POSSIBILITY OF SUCH DAMAGE.
-->
<mujoco model="anymal_d">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" cone="pyramidal"/>

  <default>
    <default class="collision">
      <geom contype="2" conaffinity="1" condim="3" friction="1 0.005 0.0001" group="3" rgba="0.6 0.6 0.6 1"/>
      <default class="foot">
        <geom rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
    <default class="anydrive">
      <position kp="300" kv="6" forcerange="-80 80"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" contype="1" conaffinity="2" condim="3" friction="1 0.005 0.0001" rgba="0.8 0.8 0.8 1"/>
    <body name="base" pos="0 0 0.62">
      <inertial pos="0.0133468 -3.28103e-05 0.0273101" mass="31.8517" fullinertia="0.53203959 1.8726713 1.6997437 0.0088415329 -0.15669447 0.005791074"/>
      <freejoint name="root"/>
      <site name="imu" pos="0 0 0"/>
      <geom name="base_box0" class="collision" type="box" size="0.447 0.08075 0.128" pos="0 0 0.016"/>
      <geom name="base_cylinder1" class="collision" type="cylinder" size="0.089 0.0741" pos="0.2353 0.08075 0" quat="0.707106781 0 0.707106781 0"/>
      <geom name="base_cylinder2" class="collision" type="cylinder" size="0.089 0.0741" pos="0.2353 -0.08075 0" quat="0.707106781 0 0.707106781 0"/>
      <geom name="base_cylinder3" class="collision" type="cylinder" size="0.089 0.0741" pos="-0.2353 0.08075 0" quat="0.707106781 0 0.707106781 0"/>
      <geom name="base_cylinder4" class="collision" type="cylinder" size="0.089 0.0741" pos="-0.2353 -0.08075 0" quat="0.707106781 0 0.707106781 0"/>
      <geom name="lidar_cylinder0" class="collision" type="cylinder" size="0.07 0.06775" pos="-0.31 0 0.1585" quat="0 0 0 1"/>
      <geom name="inspection_payload_mount_box0" class="collision" type="box" size="0.08 0.0675 0.0075" pos="0.14253 0 0.092"/>
      <geom name="inspection_payload_pan_box0" class="collision" type="box" size="0.09 0.12 0.105" pos="0.14253 0 0.24"/>
      <body name="LF_HIP" pos="0.304 0.109 0">
        <inertial pos="0.035047 -0.00122677 0" mass="0.36586" fullinertia="0.0002385235 0.00055824567 0.00044332112 3.2553594e-06 1.268e-08 1.811e-08"/>
        <joint name="LF_HAA" axis="1 0 0" range="-0.7853985 0.6108655"/>
        <body name="LF_THIGH" pos="0.069 0.006 0" quat="0.707106781 0 0 -0.707106781">
          <inertial pos="-0.0905113 -8.79548e-05 -0.140188" mass="5.1322" fullinertia="0.10488023 0.10795878 0.013932881 -0.00014199042 -0.02005945 0.00040300045"/>
          <joint name="LF_HFE" axis="-1 0 0" range="-9.424778 9.424778"/>
          <geom name="LF_HFE_drive_cylinder0" class="collision" type="cylinder" size="0.05375 0.0595" pos="-0.0595 0 0" quat="0.707106781 0 0.707106781 0"/>
          <geom name="LF_thigh_fixed_cylinder0" class="collision" type="cylinder" size="0.07 0.041565" pos="-0.105195 0 0" quat="0.5 0.5 0.5 0.5"/>
          <geom name="LF_thigh_fixed_box1" class="collision" type="box" size="0.0465 0.0315 0.1425" pos="-0.09513 0 -0.1425" quat="0.707106781 0 0 0.707106781"/>
          <geom name="LF_thigh_fixed_cylinder2" class="collision" type="cylinder" size="0.07 0.041565" pos="-0.085065 0 -0.285" quat="0.5 0.5 0.5 0.5"/>
          <geom name="LF_KFE_drive_cylinder0" class="collision" type="cylinder" size="0.05375 0.0595" pos="-0.121 0 -0.285" quat="0 -0.707106781 0 0.707106781"/>
          <body name="LF_SHANK" pos="-0.1805 0 -0.285" quat="0 0 0 1">
            <inertial pos="0.00893208 -0.0218162 0.000419159" mass="0.49954" fullinertia="0.0016711902 0.00055047626 0.0012741431 -2.1275895e-05 1.7120885e-06 -1.6869857e-05"/>
            <joint name="LF_KFE" axis="1 0 0" range="-9.424778 9.424778"/>
            <geom name="LF_shank_fixed_cylinder0" class="collision" type="cylinder" size="0.071 0.02866" pos="0 0 0" quat="0.5 0.5 -0.5 -0.5"/>
            <geom name="LF_shank_fixed_box1" class="collision" type="box" size="0.066415 0.04151 0.02866" pos="0 -0.066415 0" quat="0.5 0.5 -0.5 -0.5"/>
            <body name="LF_FOOT" pos="0.02225 -0.1 -0.39246" quat="0.707106781 0 0 -0.707106781">
              <inertial pos="0 -0.01559 0.15004" mass="0.29644" fullinertia="0.0051426317 0.0051315957 0.00011890148 1.46e-09 6.85e-09 0.00016323086"/>
              <geom name="LF_FOOT_cylinder0" class="collision" type="cylinder" size="0.0175 0.19786" pos="0 -0.0168912 0.228243"/>
              <geom name="LF_FOOT_sphere1" class="foot" type="sphere" size="0.031455" pos="0 -0.00814115 0.0303832"/>
            </body>
          </body>
        </body>
      </body>
      <body name="RF_HIP" pos="0.304 -0.109 0">
        <inertial pos="0.035047 0.00122677 0" mass="0.36586" fullinertia="0.0002385235 0.00055824567 0.00044332112 -3.2553594e-06 1.268e-08 -1.811e-08"/>
        <joint name="RF_HAA" axis="1 0 0" range="-0.6108655 0.7853985"/>
        <body name="RF_THIGH" pos="0.069 -0.006 0" quat="0.707106781 0 0 0.707106781">
          <inertial pos="-0.0905113 8.79548e-05 -0.140188" mass="5.1322" fullinertia="0.10488023 0.10795878 0.013932881 0.00028126775 -0.02005945 -0.00024219467"/>
          <joint name="RF_HFE" axis="1 0 0" range="-9.424778 9.424778"/>
          <geom name="RF_HFE_drive_cylinder0" class="collision" type="cylinder" size="0.05375 0.0595" pos="-0.0595 0 0" quat="0.707106781 0 0.707106781 0"/>
          <geom name="RF_thigh_fixed_cylinder0" class="collision" type="cylinder" size="0.07 0.041565" pos="-0.105195 0 0" quat="0.5 0.5 -0.5 -0.5"/>
          <geom name="RF_thigh_fixed_box1" class="collision" type="box" size="0.0465 0.0315 0.1425" pos="-0.09513 0 -0.1425" quat="0.707106781 0 0 -0.707106781"/>
          <geom name="RF_thigh_fixed_cylinder2" class="collision" type="cylinder" size="0.07 0.041565" pos="-0.085065 0 -0.285" quat="0.5 0.5 -0.5 -0.5"/>
          <geom name="RF_KFE_drive_cylinder0" class="collision" type="cylinder" size="0.05375 0.0595" pos="-0.121 0 -0.285" quat="0 -0.707106781 0 0.707106781"/>
          <body name="RF_SHANK" pos="-0.1805 0 -0.285" quat="0 0 0 1">
            <inertial pos="0.00893208 0.0218162 0.000419159" mass="0.49954" fullinertia="0.0016711902 0.00055047626 0.0012741431 2.1275895e-05 1.7120885e-06 1.6869857e-05"/>
            <joint name="RF_KFE" axis="-1 0 0" range="-9.424778 9.424778"/>
            <geom name="RF_shank_fixed_cylinder0" class="collision" type="cylinder" size="0.071 0.02866" pos="0 0 0" quat="0.5 0.5 0.5 0.5"/>
            <geom name="RF_shank_fixed_box1" class="collision" type="box" size="0.066415 0.04151 0.02866" pos="0 0.066415 0" quat="0.5 0.5 0.5 0.5"/>
            <body name="RF_FOOT" pos="0.02225 0.1 -0.39246" quat="0.707106781 0 0 0.707106781">
              <inertial pos="0 0.01559 0.15004" mass="0.29644" fullinertia="0.0051426317 0.0051315957 0.00011890148 -1.46e-09 6.85e-09 -0.00016323086"/>
              <geom name="RF_FOOT_cylinder0" class="collision" type="cylinder" size="0.0175 0.19786" pos="0 0.0168912 0.228243"/>
              <geom name="RF_FOOT_sphere1" class="foot" type="sphere" size="0.031455" pos="0 0.00814115 0.0303832"/>
            </body>
          </body>
        </body>
      </body>
      <body name="LH_HIP" pos="-0.304 0.109 0" quat="0 0 0 1">
        <inertial pos="0.035047 0.00122677 0" mass="0.36586" fullinertia="0.0002385235 0.00055824567 0.00044332112 -3.2553594e-06 1.268e-08 -1.811e-08"/>
        <joint name="LH_HAA" axis="-1 0 0" range="-0.7853985 0.6108655"/>
        <body name="LH_THIGH" pos="0.069 -0.006 0" quat="0.707106781 0 0 0.707106781">
          <inertial pos="-0.0905113 8.79548e-05 -0.140188" mass="5.1322" fullinertia="0.10488023 0.10795878 0.013932881 0.00028126775 -0.02005945 -0.00024219467"/>
          <joint name="LH_HFE" axis="-1 0 0" range="-9.424778 9.424778"/>
          <geom name="LH_HFE_drive_cylinder0" class="collision" type="cylinder" size="0.05375 0.0595" pos="-0.0595 0 0" quat="0.707106781 0 0.707106781 0"/>
          <geom name="LH_thigh_fixed_cylinder0" class="collision" type="cylinder" size="0.07 0.041565" pos="-0.105195 0 0" quat="0.5 0.5 0.5 0.5"/>
          <geom name="LH_thigh_fixed_box1" class="collision" type="box" size="0.0465 0.0315 0.1425" pos="-0.09513 0 -0.1425" quat="0.707106781 0 0 0.707106781"/>
          <geom name="LH_thigh_fixed_cylinder2" class="collision" type="cylinder" size="0.07 0.041565" pos="-0.085065 0 -0.285" quat="0.5 0.5 0.5 0.5"/>
          <geom name="LH_KFE_drive_cylinder0" class="collision" type="cylinder" size="0.05375 0.0595" pos="-0.121 0 -0.285" quat="0 -0.707106781 0 0.707106781"/>
          <body name="LH_SHANK" pos="-0.1805 0 -0.285" quat="0 0 0 1">
            <inertial pos="0.00893208 0.0218162 0.000419159" mass="0.49954" fullinertia="0.0016711902 0.00055047626 0.0012741431 2.1275895e-05 1.7120885e-06 1.6869857e-05"/>
            <joint name="LH_KFE" axis="1 0 0" range="-9.424778 9.424778"/>
            <geom name="LH_shank_fixed_cylinder0" class="collision" type="cylinder" size="0.071 0.02866" pos="0 0 0" quat="0.5 0.5 -0.5 -0.5"/>
            <geom name="LH_shank_fixed_box1" class="collision" type="box" size="0.066415 0.04151 0.02866" pos="0 0.066415 0" quat="0.5 0.5 -0.5 -0.5"/>
            <body name="LH_FOOT" pos="0.02225 0.1 -0.39246" quat="0.707106781 0 0 -0.707106781">
              <inertial pos="0 -0.01559 0.15004" mass="0.29644" fullinertia="0.0051426317 0.0051315957 0.00011890148 -1.46e-09 -6.85e-09 0.00016323086"/>
              <geom name="LH_FOOT_cylinder0" class="collision" type="cylinder" size="0.0175 0.19786" pos="0 -0.0168912 0.228243"/>
              <geom name="LH_FOOT_sphere1" class="foot" type="sphere" size="0.031455" pos="0 -0.00814115 0.0303832"/>
            </body>
          </body>
        </body>
      </body>
      <body name="RH_HIP" pos="-0.304 -0.109 0" quat="0 0 0 1">
        <inertial pos="0.035047 -0.00122677 0" mass="0.36586" fullinertia="0.0002385235 0.00055824567 0.00044332112 3.2553594e-06 1.268e-08 1.811e-08"/>
        <joint name="RH_HAA" axis="-1 0 0" range="-0.6108655 0.7853985"/>
        <body name="RH_THIGH" pos="0.069 0.006 0" quat="0.707106781 0 0 -0.707106781">
          <inertial pos="-0.0905113 -8.79548e-05 -0.140188" mass="5.1322" fullinertia="0.10488023 0.10795878 0.013932881 -0.00014199042 -0.02005945 0.00040300045"/>
          <joint name="RH_HFE" axis="1 0 0" range="-9.424778 9.424778"/>
          <geom name="RH_HFE_drive_cylinder0" class="collision" type="cylinder" size="0.05375 0.0595" pos="-0.0595 0 0" quat="0.707106781 0 0.707106781 0"/>
          <geom name="RH_thigh_fixed_cylinder0" class="collision" type="cylinder" size="0.07 0.041565" pos="-0.105195 0 0" quat="0.5 0.5 -0.5 -0.5"/>
          <geom name="RH_thigh_fixed_box1" class="collision" type="box" size="0.0465 0.0315 0.1425" pos="-0.09513 0 -0.1425" quat="0.707106781 0 0 -0.707106781"/>
          <geom name="RH_thigh_fixed_cylinder2" class="collision" type="cylinder" size="0.07 0.041565" pos="-0.085065 0 -0.285" quat="0.5 0.5 -0.5 -0.5"/>
          <geom name="RH_KFE_drive_cylinder0" class="collision" type="cylinder" size="0.05375 0.0595" pos="-0.121 0 -0.285" quat="0 -0.707106781 0 0.707106781"/>
          <body name="RH_SHANK" pos="-0.1805 0 -0.285" quat="0 0 0 1">
            <inertial pos="0.00893208 -0.0218162 0.000419159" mass="0.49954" fullinertia="0.0016711902 0.00055047626 0.0012741431 -2.1275895e-05 1.7120885e-06 -1.6869857e-05"/>
            <joint name="RH_KFE" axis="-1 0 0" range="-9.424778 9.424778"/>
            <geom name="RH_shank_fixed_cylinder0" class="collision" type="cylinder" size="0.071 0.02866" pos="0 0 0" quat="0.5 0.5 0.5 0.5"/>
            <geom name="RH_shank_fixed_box1" class="collision" type="box" size="0.066415 0.04151 0.02866" pos="0 -0.066415 0" quat="0.5 0.5 0.5 0.5"/>
            <body name="RH_FOOT" pos="0.02225 -0.1 -0.39246" quat="0.707106781 0 0 0.707106781">
              <inertial pos="0 0.01559 0.15004" mass="0.29644" fullinertia="0.0051426317 0.0051315957 0.00011890148 1.46e-09 -6.85e-09 -0.00016323086"/>
              <geom name="RH_FOOT_cylinder0" class="collision" type="cylinder" size="0.0175 0.19786" pos="0 0.0168912 0.228243"/>
              <geom name="RH_FOOT_sphere1" class="foot" type="sphere" size="0.031455" pos="0 0.00814115 0.0303832"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="LF_HAA" joint="LF_HAA" class="anydrive"/>
    <position name="LF_HFE" joint="LF_HFE" class="anydrive"/>
    <position name="LF_KFE" joint="LF_KFE" class="anydrive"/>
    <position name="RF_HAA" joint="RF_HAA" class="anydrive"/>
    <position name="RF_HFE" joint="RF_HFE" class="anydrive"/>
    <position name="RF_KFE" joint="RF_KFE" class="anydrive"/>
    <position name="LH_HAA" joint="LH_HAA" class="anydrive"/>
    <position name="LH_HFE" joint="LH_HFE" class="anydrive"/>
    <position name="LH_KFE" joint="LH_KFE" class="anydrive"/>
    <position name="RH_HAA" joint="RH_HAA" class="anydrive"/>
    <position name="RH_HFE" joint="RH_HFE" class="anydrive"/>
    <position name="RH_KFE" joint="RH_KFE" class="anydrive"/>
  </actuator>

  <sensor>
    <actuatorfrc name="LF_HAA_torque" actuator="LF_HAA"/>
    <actuatorfrc name="LF_HFE_torque" actuator="LF_HFE"/>
    <actuatorfrc name="LF_KFE_torque" actuator="LF_KFE"/>
    <actuatorfrc name="RF_HAA_torque" actuator="RF_HAA"/>
    <actuatorfrc name="RF_HFE_torque" actuator="RF_HFE"/>
    <actuatorfrc name="RF_KFE_torque" actuator="RF_KFE"/>
    <actuatorfrc name="LH_HAA_torque" actuator="LH_HAA"/>
    <actuatorfrc name="LH_HFE_torque" actuator="LH_HFE"/>
    <actuatorfrc name="LH_KFE_torque" actuator="LH_KFE"/>
    <actuatorfrc name="RH_HAA_torque" actuator="RH_HAA"/>
    <actuatorfrc name="RH_HFE_torque" actuator="RH_HFE"/>
    <actuatorfrc name="RH_KFE_torque" actuator="RH_KFE"/>
    <contact name="base_contact" body1="base" data="force" reduce="netforce"/>
    <contact name="LF_THIGH_contact" body1="LF_THIGH" data="force" reduce="netforce"/>
    <contact name="RF_THIGH_contact" body1="RF_THIGH" data="force" reduce="netforce"/>
    <contact name="LH_THIGH_contact" body1="LH_THIGH" data="force" reduce="netforce"/>
    <contact name="RH_THIGH_contact" body1="RH_THIGH" data="force" reduce="netforce"/>
    <contact name="LF_FOOT_contact" body1="LF_FOOT" data="force" reduce="netforce"/>
    <contact name="RF_FOOT_contact" body1="RF_FOOT" data="force" reduce="netforce"/>
    <contact name="LH_FOOT_contact" body1="LH_FOOT" data="force" reduce="netforce"/>
    <contact name="RH_FOOT_contact" body1="RH_FOOT" data="force" reduce="netforce"/>
  </sensor>
</mujoco>
