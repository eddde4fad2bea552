# Bolt type M12x260: the long bolt of the paper (Figs. 3a and 5a).
# Coefficients are the caption parameters of Figs. 3a/5a; geometry and c_u = c_theta = 1
# follow the assumptions of paper-notes.md. The paper's experimental data are not public.
name: M12x260
description: M12 bolt, 260 mm, effective length 253.5 mm (paper Figs. 3a, 5a caption parameters)
synthetic: false
geometry: {length_m: 0.2535, diameter_m: 0.012}
material: {youngs_modulus_pa: 207.0e9, density_kg_m3: 7850.0}
boundary: {c1: 2.0e5, c2: 0.35, c3: 20.0, c4: 0.8, c_u: 1.0, c_theta: 1.0}
damping: {cbar_u: 1.2e-3, cbar_theta: 1.2e-3, d_e: 5.0e-3, d_i: 0.0}
tension_range_kN: [0.0, 45.0]
n_modes: 3
discrepancy: {frequency_rel_std: 1.0e-3, damping_log_std: 0.10}
