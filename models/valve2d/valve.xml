<!-- The 2D digital servo valve (Ruan, Ukrainetz & Burton): stepper rotor, elastic
     coupling and spool on one axis (world x). Geometry from physics.md section 5.
     Physical parameters here are placeholders: valve2d.sim.model writes the values
     of one ValveParameters object into the compiled model (never into this text). -->
<mujoco model="valve2d">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="2.5e-5" integrator="implicitfast" gravity="0 0 0">
    <!-- one axis, no contacts, limits or equality constraints -->
    <flag contact="disable" constraint="disable"/>
  </option>
  <!-- userdata: phase_current_a, phase_current_b, field_angle, imposed_spool_angle -->
  <size nuserdata="4"/>

  <extension>
    <plugin plugin="valve2d.valve">
      <instance name="valve"/>
    </plugin>
  </extension>

  <custom>
    <numeric name="valve2d/R" data="6.0e-3"/>
    <numeric name="valve2d/r_d" data="1.2e-3"/>
    <numeric name="valve2d/beta" data="0.79936"/>
    <numeric name="valve2d/h0" data="0.11e-3"/>
    <numeric name="valve2d/C_d" data="0.61"/>
    <numeric name="valve2d/rho" data="870"/>
    <numeric name="valve2d/p_s" data="21e6"/>
    <numeric name="valve2d/G_l" data="0"/>
    <numeric name="valve2d/L_V" data="1.0e-3"/>
    <numeric name="valve2d/bulk_modulus" data="1.4e9"/>
    <numeric name="valve2d/oil_compressible" data="0"/>
    <numeric name="valve2d/F_c" data="0"/>
    <numeric name="valve2d/T_m" data="0.18"/>
    <numeric name="valve2d/Z" data="50"/>
    <numeric name="valve2d/T_d" data="0"/>
    <numeric name="valve2d/tau_e" data="0"/>
    <numeric name="valve2d/T_f" data="0"/>
    <numeric name="valve2d/T_L" data="0"/>
    <numeric name="valve2d/valve_experiment" data="0"/>
    <!-- discovered terms (docs/physics.md 12): [n, then per term port, kind, variable, p1, p2, c] -->
    <numeric name="valve2d/discrepancy" size="49"/>
  </custom>

  <asset>
    <material name="steel" rgba="0.72 0.74 0.78 1" specular="0.6" shininess="0.6"/>
    <material name="sleeve" rgba="0.55 0.65 0.85 0.18"/>
    <material name="groove" rgba="0.95 0.75 0.1 1"/>
    <material name="supply" rgba="0.85 0.15 0.15 1"/>
    <material name="tank" rgba="0.15 0.35 0.9 1"/>
    <material name="rotor" rgba="0.25 0.25 0.28 1"/>
    <!-- the sleeve's spiral groove: a band along the helix x = -R tan(beta) psi, psi in [-60, 60] deg -->
    <mesh name="groove" vertex="0.00596114 -0.003025 -0.00523945 0.00596114 -0.0033 -0.00571577 0.00696114 -0.0033 -0.00571577 0.00696114 -0.003025 -0.00523945 0.00542271 -0.00347014 -0.00495587 0.00542271 -0.0037856 -0.0054064 0.00642271 -0.0037856 -0.0054064 0.00642271 -0.00347014 -0.00495587 0.00488428 -0.00388887 -0.00463457 0.00488428 -0.0042424 -0.00505589 0.00588428 -0.0042424 -0.00505589 0.00588428 -0.00388887 -0.00463457 0.00434586 -0.004278 -0.004278 0.00434586 -0.0046669 -0.0046669 0.00534586 -0.0046669 -0.0046669 0.00534586 -0.004278 -0.004278 0.00380743 -0.00463457 -0.00388887 0.00380743 -0.00505589 -0.0042424 0.00480743 -0.00505589 -0.0042424 0.00480743 -0.00463457 -0.00388887 0.003269 -0.00495587 -0.00347014 0.003269 -0.0054064 -0.0037856 0.004269 -0.0054064 -0.0037856 0.004269 -0.00495587 -0.00347014 0.00273057 -0.00523945 -0.003025 0.00273057 -0.00571577 -0.0033 0.00373057 -0.00571577 -0.0033 0.00373057 -0.00523945 -0.003025 0.00219214 -0.00548316 -0.00255684 0.00219214 -0.00598163 -0.00278928 0.00319214 -0.00598163 -0.00278928 0.00319214 -0.00548316 -0.00255684 0.00165371 -0.00568514 -0.00206922 0.00165371 -0.00620197 -0.00225733 0.00265371 -0.00620197 -0.00225733 0.00265371 -0.00568514 -0.00206922 0.00111529 -0.00584385 -0.00156586 0.00111529 -0.00637511 -0.00170821 0.00211529 -0.00637511 -0.00170821 0.00211529 -0.00584385 -0.00156586 0.000576857 -0.00595809 -0.00105057 0.000576857 -0.00649973 -0.00114608 0.00157686 -0.00649973 -0.00114608 0.00157686 -0.00595809 -0.00105057 3.84284e-05 -0.00602698 -0.000527292 3.84284e-05 -0.00657489 -0.000575228 0.00103843 -0.00657489 -0.000575228 0.00103843 -0.00602698 -0.000527292 -0.0005 -0.00605 0 -0.0005 -0.0066 0 0.0005 -0.0066 0 0.0005 -0.00605 0 -0.00103843 -0.00602698 0.000527292 -0.00103843 -0.00657489 0.000575228 -3.84284e-05 -0.00657489 0.000575228 -3.84284e-05 -0.00602698 0.000527292 -0.00157686 -0.00595809 0.00105057 -0.00157686 -0.00649973 0.00114608 -0.000576857 -0.00649973 0.00114608 -0.000576857 -0.00595809 0.00105057 -0.00211529 -0.00584385 0.00156586 -0.00211529 -0.00637511 0.00170821 -0.00111529 -0.00637511 0.00170821 -0.00111529 -0.00584385 0.00156586 -0.00265371 -0.00568514 0.00206922 -0.00265371 -0.00620197 0.00225733 -0.00165371 -0.00620197 0.00225733 -0.00165371 -0.00568514 0.00206922 -0.00319214 -0.00548316 0.00255684 -0.00319214 -0.00598163 0.00278928 -0.00219214 -0.00598163 0.00278928 -0.00219214 -0.00548316 0.00255684 -0.00373057 -0.00523945 0.003025 -0.00373057 -0.00571577 0.0033 -0.00273057 -0.00571577 0.0033 -0.00273057 -0.00523945 0.003025 -0.004269 -0.00495587 0.00347014 -0.004269 -0.0054064 0.0037856 -0.003269 -0.0054064 0.0037856 -0.003269 -0.00495587 0.00347014 -0.00480743 -0.00463457 0.00388887 -0.00480743 -0.00505589 0.0042424 -0.00380743 -0.00505589 0.0042424 -0.00380743 -0.00463457 0.00388887 -0.00534586 -0.004278 0.004278 -0.00534586 -0.0046669 0.0046669 -0.00434586 -0.0046669 0.0046669 -0.00434586 -0.004278 0.004278 -0.00588428 -0.00388887 0.00463457 -0.00588428 -0.0042424 0.00505589 -0.00488428 -0.0042424 0.00505589 -0.00488428 -0.00388887 0.00463457 -0.00642271 -0.00347014 0.00495587 -0.00642271 -0.0037856 0.0054064 -0.00542271 -0.0037856 0.0054064 -0.00542271 -0.00347014 0.00495587 -0.00696114 -0.003025 0.00523945 -0.00696114 -0.0033 0.00571577 -0.00596114 -0.0033 0.00571577 -0.00596114 -0.003025 0.00523945"
          face="0 1 5 0 5 4 1 2 6 1 6 5 2 3 7 2 7 6 3 0 4 3 4 7 4 5 9 4 9 8 5 6 10 5 10 9 6 7 11 6 11 10 7 4 8 7 8 11 8 9 13 8 13 12 9 10 14 9 14 13 10 11 15 10 15 14 11 8 12 11 12 15 12 13 17 12 17 16 13 14 18 13 18 17 14 15 19 14 19 18 15 12 16 15 16 19 16 17 21 16 21 20 17 18 22 17 22 21 18 19 23 18 23 22 19 16 20 19 20 23 20 21 25 20 25 24 21 22 26 21 26 25 22 23 27 22 27 26 23 20 24 23 24 27 24 25 29 24 29 28 25 26 30 25 30 29 26 27 31 26 31 30 27 24 28 27 28 31 28 29 33 28 33 32 29 30 34 29 34 33 30 31 35 30 35 34 31 28 32 31 32 35 32 33 37 32 37 36 33 34 38 33 38 37 34 35 39 34 39 38 35 32 36 35 36 39 36 37 41 36 41 40 37 38 42 37 42 41 38 39 43 38 43 42 39 36 40 39 40 43 40 41 45 40 45 44 41 42 46 41 46 45 42 43 47 42 47 46 43 40 44 43 44 47 44 45 49 44 49 48 45 46 50 45 50 49 46 47 51 46 51 50 47 44 48 47 48 51 48 49 53 48 53 52 49 50 54 49 54 53 50 51 55 50 55 54 51 48 52 51 52 55 52 53 57 52 57 56 53 54 58 53 58 57 54 55 59 54 59 58 55 52 56 55 56 59 56 57 61 56 61 60 57 58 62 57 62 61 58 59 63 58 63 62 59 56 60 59 60 63 60 61 65 60 65 64 61 62 66 61 66 65 62 63 67 62 67 66 63 60 64 63 64 67 64 65 69 64 69 68 65 66 70 65 70 69 66 67 71 66 71 70 67 64 68 67 68 71 68 69 73 68 73 72 69 70 74 69 74 73 70 71 75 70 75 74 71 68 72 71 72 75 72 73 77 72 77 76 73 74 78 73 78 77 74 75 79 74 79 78 75 72 76 75 76 79 76 77 81 76 81 80 77 78 82 77 82 81 78 79 83 78 83 82 79 76 80 79 80 83 80 81 85 80 85 84 81 82 86 81 86 85 82 83 87 82 87 86 83 80 84 83 84 87 84 85 89 84 89 88 85 86 90 85 90 89 86 87 91 86 91 90 87 84 88 87 88 91 88 89 93 88 93 92 89 90 94 89 94 93 90 91 95 90 95 94 91 88 92 91 92 95 92 93 97 92 97 96 93 94 98 93 98 97 94 95 99 94 99 98 95 92 96 95 96 99 0 2 1 0 3 2 96 97 98 96 98 99"/>
    <material name="mark" rgba="0.1 0.8 0.3 1"/>
  </asset>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
      <default class="hole">
        <geom type="cylinder" size="1.2e-3 0.15e-3" zaxis="0 1 0"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- housing: the sleeve and its spiral groove (fixed) -->
    <geom name="sleeve" class="visual" type="cylinder" size="7.5e-3 12e-3" pos="-1e-3 0 0"
          zaxis="1 0 0" material="sleeve"/>
    <geom name="groove" class="visual" type="mesh" mesh="groove" material="groove"/>

    <!-- stepper rotor (hinge about the spool axis) -->
    <body name="rotor" pos="30e-3 0 0">
      <joint name="rotor" type="hinge" axis="1 0 0"/>
      <inertial pos="0 0 0" mass="0.05" diaginertia="9.6e-7 1e-5 1e-5"/>
      <geom class="visual" type="cylinder" size="9e-3 5e-3" zaxis="1 0 0" material="rotor"/>
      <geom class="visual" type="box" size="5.2e-3 1e-3 9.3e-3" material="mark"/>
    </body>

    <!-- spool: rotation theta and axial slide x on one axis -->
    <body name="spool" pos="0 0 0">
      <joint name="spool_rotation" type="hinge" axis="1 0 0"/>
      <joint name="spool_slide" type="slide" axis="1 0 0"/>
      <inertial pos="0 0 0" mass="0.030" diaginertia="5.4e-7 1e-5 1e-5"/>
      <geom name="land" class="visual" type="cylinder" size="6e-3 10e-3" zaxis="1 0 0"
            material="steel"/>
      <geom name="shaft" class="visual" type="cylinder" size="2e-3 8e-3" pos="18e-3 0 0"
            zaxis="1 0 0" material="steel"/>
      <!-- holes A (supply) and B (tank) straddle the groove, each overlapping it by h0 normal to its edge -->
      <geom name="hole_a" class="hole" pos="2.0635e-3 -6.0e-3 0" material="supply"/>
      <geom name="hole_b" class="hole" pos="-2.0635e-3 -6.0e-3 0" material="tank"/>
      <geom name="index_mark" class="visual" type="box" size="9e-3 0.25e-3 0.25e-3"
            pos="0 0 6.05e-3" material="mark"/>
    </body>
  </worldbody>

  <tendon>
    <!-- elastic coupling: torsion spring k_t and damping c_t on theta_r - theta -->
    <fixed name="coupling" stiffness="100" damping="1e-4" springlength="0">
      <joint joint="rotor" coef="1"/>
      <joint joint="spool_rotation" coef="-1"/>
    </fixed>
  </tendon>

  <actuator>
    <plugin name="stepper" joint="rotor" plugin="valve2d.valve" instance="valve"/>
    <plugin name="bridge" joint="spool_slide" plugin="valve2d.valve" instance="valve"/>
    <plugin name="spool_torque" joint="spool_rotation" plugin="valve2d.valve"
            instance="valve"/>
    <!-- numerics only: the plugin writes the exact local velocity slope of the spool's
         regularised Coulomb friction into this ctrl so implicitfast treats it
         implicitly; the plugin adds slope*qvel back. Group 3 is disabled (skipped)
         while rotary_friction is off. -->
    <general name="spool_rotation_damping" joint="spool_rotation" gaintype="affine"
             gainprm="0 0 -1" ctrllimited="false" group="3"/>
  </actuator>
</mujoco>
