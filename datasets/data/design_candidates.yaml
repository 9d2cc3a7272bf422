# Candidate experiments for `evertcal design`: one sweep on one new tube each, at the seed's
# tube sizes (R = 12.7 mm; t = 0.0508 mm LDPE, 0.12 mm nylon) and step sizes (1 g loads,
# 1 in lengths, 0.25 psi pressures). Every combination of a block's lists is one candidate.
candidates:
  - material: LDPE
    construction: everted
    scene: load_sweep
    length: [0.254 m, 0.357 m, 0.508 m]
    pressure: [6.89 kPa, 10.34 kPa, 13.79 kPa, 17.24 kPa, 20.68 kPa, 24.13 kPa, 27.58 kPa]
    radius: 12.7 mm
    thickness: 0.0508 mm
    start: 1 g
    step: 1 g
  - material: LDPE
    construction: everted
    scene: length_sweep
    load: 15.8 g
    pressure: [10.34 kPa, 17.24 kPa, 27.58 kPa]
    radius: 12.7 mm
    thickness: 0.0508 mm
    start: 6 in
    step: 1 in
  - material: LDPE
    construction: everted
    scene: pressure_sweep
    load: 15.8 g
    length: [0.357 m, 0.508 m]
    radius: 12.7 mm
    thickness: 0.0508 mm
    start: 27.58 kPa
    step: 0.25 psi
