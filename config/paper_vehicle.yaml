# The paper's vehicle (Sanchez, Parra-Vega et al., Sec. III-A), in the simulator's frames.
# Node: quad_sim (quad_sim_node). Frames: world ENU, body FLU (REP 103).
quad_sim:
  ros__parameters:
    vehicle:
      mass_kg: 0.422
      gravity_mps2: 9.81
      # The paper prints J in its body frame A (FRD), diagonal x1e-3 and products x1e-9:
      #   J11 = 2.098e-3, J22 = 2.102e-3, J33 = 4.068e-9 (!), J12 = 63577.538e-9,
      #   J13 = -2002.648e-9, J23 = 286.186e-9 [kg m^2].
      # ERRATUM: J33 must be 4.068e-3. As printed (4.068e-9) the principal moments violate the
      # triangle inequality J1 + J2 >= J3 required of any rigid body, and the closed loop diverges
      # within milliseconds (docs/paper-notes.md). J33 = 4.068e-3 ~ J11 + J22, a flat cross frame.
      # FRD -> FLU: J' = C J C, C = diag(1, -1, -1): J12 and J13 change sign, J23 does not.
      inertia_flu_kgm2: [2.098e-3, -6.3577538e-5, 2.002648e-6,
                         -6.3577538e-5, 2.102e-3, 2.86186e-7,
                         2.002648e-6, 2.86186e-7, 4.068e-3]
    # Fixed RK4 step of the plant (the paper used RK8 at 1 ms).
    plant_dt_s: 0.001
