# Bolt type M12x140: calibrated by calibrate-bolt on 2026-12-12T11:28:48+00:00
# from training/M12x140.csv (sha256 2a72e12a833f7593...).
# Calibrated on SYNTHETIC training data (not measurements); see provenance.
name: M12x140
description: M12 bolt, 140 mm, effective length 127 mm; calibrated on SYNTHETIC training
  data made from the paper's Figs. 3b, 5b caption parameters
synthetic: true
geometry: {length_m: 0.127, diameter_m: 0.012}
material: {youngs_modulus_pa: 207000000000.0, density_kg_m3: 7850.0}
boundary: {c1: 199727.99217203187, c2: 0.3, c3: 20.0, c4: 0.6078265601528009, c_u: 1.0,
  c_theta: 1.0}
damping: {cbar_u: 0.0005930678480953784, cbar_theta: 0.0036, d_e: 8.0e-10, d_i: 0.0}
tension_range_kN: [0.0, 45.0]
n_modes: 3
discrepancy: {frequency_rel_std: 0.0011354212245553782, damping_log_std: 0.10579251081162468}
calibration:
  training_data: training/M12x140.csv
  free_parameters:
    c1:
      initial: 200000.0
      bounds: [2000.0, 20000000.0]
    c2:
      initial: 0.3
      bounds: [0.003, 30.0]
    c3:
      initial: 20.0
      bounds: [0.2, 2000.0]
    c4:
      initial: 0.6
      bounds: [0.006, 60.0]
    cbar_u:
      initial: 0.0006
      bounds: [5.999999999999999e-06, 0.06]
    cbar_theta:
      initial: 0.0036
      bounds: [3.6e-05, 0.36]
    d_e:
      initial: 8.0e-10
      bounds: [8.0e-12, 8.0e-08]
  seed: 0
posterior: {samples_file: M12x140.posterior.npz, predictive_file: M12x140.predictive.npz,
  n_samples: 11840, converged: true}
provenance:
  tool: calibrate-bolt (bolt-tension 0.1.0)
  date: '2026-12-12T11:28:48+00:00'
  data_file: training/M12x140.csv
  data_sha256: 2a72e12a833f75936356b4cbef6d2b6466ad9613dc2da15ba7e3b9bc7e190283
  data_kind: csv
  n_points: 32
  synthetic_data: true
  method: least squares (frequency, then damping) + emcee posterior
  loss: linear
  sigma_f: 0.0011354212245553782
  sigma_zeta: 0.10579251081162468
  rmse_frequency_hz: 3.5192209711820497
  rmse_damping: 0.00019449194350538312
  estimated: [c1, c4, cbar_u]
  not_identified: [c2, c3, cbar_theta, d_e]
  log_std: {c1: 0.0017779634509912275, c2: null, c3: null, c4: 0.025510727721829437,
    cbar_u: 0.023193675368364447, cbar_theta: null, d_e: null}
  notes: [c2 is not constrained by the data (log standard error 6.32e+04 > 2.0); fixed
      at its initial value 0.3, c3 is not constrained by the data (log standard error
      16.7 > 2.0); fixed at its initial value 20, d_e is not constrained by the data
      (log standard error 1.97e+03 > 2.0); fixed at its initial value 8e-10, cbar_theta
      is not constrained by the data (log standard error 106 > 2.0); fixed at its
      initial value 0.0036]
  bayes:
    walkers: 32
    steps: 3000
    tau_max_steps: 19.39165596553831
    acceptance: 0.403
    converged: true
    messages: []
