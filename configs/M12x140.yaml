# Bolt type M12x140: the short bolt of the paper (Figs. 3b and 5b).
# Coefficients are the caption parameters of Figs. 3b/5b (d_e = 8e-10 is effectively zero);
# geometry and c_u = c_theta = 1 follow paper-notes.md. The paper's data are not public.
name: M12x140
description: M12 bolt, 140 mm, effective length 127 mm (paper Figs. 3b, 5b caption parameters)
synthetic: false
geometry: {length_m: 0.127, diameter_m: 0.012}
material: {youngs_modulus_pa: 207.0e9, density_kg_m3: 7850.0}
boundary: {c1: 2.0e5, c2: 0.3, c3: 20.0, c4: 0.6, c_u: 1.0, c_theta: 1.0}
damping: {cbar_u: 0.6e-3, cbar_theta: 3.6e-3, d_e: 8.0e-10, d_i: 0.0}
tension_range_kN: [0.0, 45.0]
n_modes: 3
discrepancy: {frequency_rel_std: 1.0e-3, damping_log_std: 0.10}
