# The rod coil of configs/rod.yaml (r = 2, alpha = 0.5, T = 6 turns) as a rod of diameter
# d = 0.1 r.  The pairwise distance condition between neighbouring turns replaces B(u) >= 0
# (docs/thick_rods.rst).  It is solved from the thin coil, with the closest partners of each
# node recomputed from the iterate.  The turns end up 0.1 r apart where they touch; the energy
# is F_thin + 0.0404.  The box |u| <= 3 is the rod model's escape guard, below |u| = 3.85 where
# a(u) has fallen to 1e-3 a(0); it is not active at the answer.
model:
  name: rod
  params: {r: 2.0, alpha: 0.5}
domain:
  T: 6
mesh:
  per_turn: 100
constraint:
  thickness: 0.1              # rod diameter in units of the cylinder radius r (0 < d < 2)
  thickness_model: pairwise   # or parallel: 2 pi B(u) >= d sqrt(1 + ubar^2)
solver:
  bounds: [-3, 3]
