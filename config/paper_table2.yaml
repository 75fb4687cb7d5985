# The paper's printed Table 2 and equations, literally (Eqs 18-19 via model `literature`;
# `--model lumped` gives Eq 15 with α = 3.5 and Eq 16).
#
# Loading this file warns that the stated 1.2 H disagrees with μ0 μr N² A_g / l = 10.9 mH:
# that is the paper's own inconsistency, reproduced on purpose. With these values the
# literature model pulls millinewtons and Eq 16 holds nothing at contact, so each pad detaches
# as soon as the pull exceeds its weight; the default configuration is the self-consistent one.
name: paper_table2
description: Table 2 and Eqs 15-19 exactly as printed

pads:
  count: 10                       # [paper]
  defaults:
    resistance_ohm: 4.5           # [paper]
    turns: 95                     # [paper]
    air_gap_area_m2: 0.0037       # [paper]
    magnetic_path_length_m: 0.385 # [paper]
    inductance_H: 1.2             # [paper] stated; checked against μ0 μr N² A_g / l
    mass_kg: 30.0                 # [assumed]
circuit:
  topology: parallel
  ammeter_resistance_ohm: 0.125   # [paper]
supply:
  profile: constant
  voltage_V: 24.0                 # [paper]
electromagnetic:
  model: literature
  literature:
    relative_permeability: 100.0  # [paper]
  lumped:
    relative_permeability: 100.0  # [paper]
    alpha: 3.5                    # [paper]
    dispersed_gap_m: 0.35         # [paper]
sequence:
  detachments: 2                  # [paper]
  pull_rate_N_per_s: 2000.0       # slow enough to see the weight-only detachment
