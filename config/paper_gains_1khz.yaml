# The paper's gains (Sec. III-B), used for both of its simulations. Node: sosm_controller.
# They are continuous-time gains: K_d/J ~ 1000 1/s. Sampled at 1 kHz the attitude loop is stable;
# at the 75 Hz motion-capture rate it diverges (docs/paper-notes.md has the sweep). Use the flight
# gain set for 75 Hz. At the paper's setting:
#   ./quadfly gains check --gains config/paper_gains_1khz.yaml --rate 1000 --latency 0 --motor-lag 0
#   measured: spectral radius 0.999, least damping 0.10, delay margin 1 ms
sosm_controller:
  ros__parameters:
    gains:
      kd_diag: [2.0, 2.0, 2.0]          # K_d, eq. 20 [N m s/rad]
      gamma_diag: [0.001, 0.001, 0.001]  # gamma, eq. 11 [rad/s^2]
      alpha: 4.0                          # eqs. 11, 14 [1/s]
      # k of eq. 15 is not given in the paper ("a tuned large enough k ... achieved numerically in
      # few samplings"): 200 1/s lets S_d fade within ~5 samples at 1 kHz.
      k_sd: 200.0
      # The paper's sigma is unbounded; this bound is far beyond anything its runs reach.
      sigma_max: 1.0e6
      k1: 8.0       # eq. 38 [N m s/m]
      k2: 6.0       # eq. 38 [N m/m]
      k1_bar: 8.0
      k2_bar: 6.0
      l1: 2.0       # eq. 44 [1/s]
      l2: 1.0       # eq. 44 [1/s^2]
      mass_kg: 0.422
      gravity_mps2: 9.81
