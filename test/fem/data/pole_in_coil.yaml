# Test geometry: a centre pole inside a fixed rectangular coil, in a closed iron frame
# (a plunger magnet). The pole has a 1 mm gap to the bottom plate and a 3 mm gap to the top
# plate, so the net force on it points down (-y). The coil belongs to no body: it stays put
# while the pole moves, and the pole's enclosure lies inside the coil's hole.
# Lengths in metres; linear iron so the test solves in seconds.
name: pole_in_coil
materials:
  iron: {kind: linear, mu_r: 1000}
boxes:
  - {name: pole,   lo: [-0.010, -0.019, -0.010], hi: [0.010, 0.017, 0.010], material: iron}
  - {name: bottom, lo: [-0.040, -0.030, -0.020], hi: [0.040, -0.020, 0.020], material: iron}
  - {name: top,    lo: [-0.040, 0.020, -0.020],  hi: [0.040, 0.030, 0.020],  material: iron}
  - {name: leg_neg, lo: [-0.040, -0.020, -0.020], hi: [-0.030, 0.020, 0.020], material: iron}
  - {name: leg_pos, lo: [0.030, -0.020, -0.020],  hi: [0.040, 0.020, 0.020],  material: iron}
coils:
  - name: coil
    axis: y               # transverse (u, v) = (z, x)
    inner: [[-0.013, -0.013], [0.013, 0.013]]
    outer: [[-0.020, -0.020], [0.020, 0.020]]
    extent: [-0.015, 0.015]
    turns: 200
    current_A: 5.0
bodies:
  - name: pole            # no enclosure: derived in the air around the pole
    boxes: [pole]
domain: {lo: [-0.1, -0.1, -0.1], hi: [0.1, 0.1, 0.1]}
symmetry:
  - {axis: x}
  - {axis: z}
mesh: {min_size_m: 0.002, max_size_m: 0.02, growth_rate: 1.6}
