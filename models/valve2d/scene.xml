<mujoco model="valve2d scene">
  <include file="valve.xml"/>

  <statistic center="5e-3 0 0" extent="0.04"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global offwidth="1280" offheight="720"/>
    <quality shadowsize="2048"/>
    <map znear="0.01"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5"
              reflectance="0.2"/>
  </asset>

  <worldbody>
    <light pos="0 -0.1 0.2" dir="0 0.4 -1" directional="true"/>
    <geom name="floor" size="0.2 0.2 0.01" pos="0 0 -0.02" type="plane" material="groundplane"
          contype="0" conaffinity="0"/>
    <camera name="side" pos="4e-3 -0.055 0.012" xyaxes="1 0 0 0 0.2 1" fovy="40"/>
    <camera name="land" pos="-2.5e-3 -0.0277 0.0033" xyaxes="1 0 0 0 0.139 0.990" fovy="45"/>
    <camera name="close" pos="0 -0.03 0.004" xyaxes="1 0 0 0 0.13 1" fovy="35"/>
  </worldbody>
</mujoco>
