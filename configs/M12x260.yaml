# Bolt type M12x260: calibrated by calibrate-bolt on 2026-12-12T11:28:04+00:00
# from training/M12x260.csv (sha256 fb1910c92e20b181...).
# Calibrated on SYNTHETIC training data (not measurements); see provenance.
name: M12x260
description: M12 bolt, 260 mm, effective length 253.5 mm; calibrated on SYNTHETIC
  training data made from the paper's Figs. 3a, 5a caption parameters
synthetic: true
geometry: {length_m: 0.2535, diameter_m: 0.012}
material: {youngs_modulus_pa: 207000000000.0, density_kg_m3: 7850.0}
boundary: {c1: 101773.60407481821, c2: 0.4649755766333863, c3: 13.118072777194072,
  c4: 0.7947717027291866, c_u: 1.0, c_theta: 1.0}
damping: {cbar_u: 0.0011918665370967728, cbar_theta: 0.0012, d_e: 0.004163518324454856,
  d_i: 0.0}
tension_range_kN: [0.0, 45.0]
n_modes: 3
discrepancy: {frequency_rel_std: 0.0008542698925626732, damping_log_std: 0.07738918939729957}
calibration:
  training_data: training/M12x260.csv
  free_parameters:
    c1:
      initial: 200000.0
      bounds: [2000.0, 20000000.0]
    c2:
      initial: 0.35
      bounds: [0.0034999999999999996, 35.0]
    c3:
      initial: 20.0
      bounds: [0.2, 2000.0]
    c4:
      initial: 0.8
      bounds: [0.008, 80.0]
    cbar_u:
      initial: 0.0012
      bounds: [1.1999999999999999e-05, 0.12]
    cbar_theta:
      initial: 0.0012
      bounds: [1.1999999999999999e-05, 0.12]
    d_e:
      initial: 0.005
      bounds: [5.0e-05, 0.5]
  seed: 0
posterior: {samples_file: M12x260.posterior.npz, predictive_file: M12x260.predictive.npz,
  n_samples: 9536, converged: true}
provenance:
  tool: calibrate-bolt (bolt-tension 0.1.0)
  date: '2026-12-12T11:28:04+00:00'
  data_file: training/M12x260.csv
  data_sha256: fb1910c92e20b181ed6ad97c7c9fe41379ed77539b87aecd241ed62afeea9f48
  data_kind: csv
  n_points: 32
  synthetic_data: true
  method: least squares (frequency, then damping) + emcee posterior
  loss: linear
  sigma_f: 0.0008542698925626732
  sigma_zeta: 0.07738918939729957
  rmse_frequency_hz: 0.6675823966902036
  rmse_damping: 8.905204570449095e-05
  estimated: [c1, c2, c3, c4, cbar_u, d_e]
  not_identified: [cbar_theta]
  log_std: {c1: 0.2732860683577924, c2: 0.5508973083679002, c3: 0.7630094301302507,
    c4: 0.055948262699242, cbar_u: 0.023557920013870776, cbar_theta: null, d_e: 0.03428991866436622}
  notes: [cbar_theta is not constrained by the data (log standard error 1.15e+03 >
      2.0); fixed at its initial value 0.0012]
  bayes:
    walkers: 32
    steps: 9000
    tau_max_steps: 174.58701757054757
    acceptance: 0.229
    converged: true
    messages: []
