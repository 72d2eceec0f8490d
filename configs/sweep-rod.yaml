# Sweep of the rod coil (r = 2, alpha = 0.5) over T = 3 ... 8, continued along T from u = 1.
#   rodopt sweep configs/sweep-rod.yaml --out results/sweep-rod --workers 2
model:
  name: rod
  params: {r: 2.0, alpha: 0.5}
mesh:
  per_turn: 50
sweep:
  T: {start: 3, stop: 8, step: 0.5}
