# Sweep of the simple model over T = 3 ... 40 (paper figures fig:x0t and fig:FvsT):
#   rodopt sweep configs/sweep-simple.yaml --out results/sweep-simple --workers 2
model:
  name: simple
mesh:
  per_turn: 100
sweep:
  T: {start: 3, stop: 40, step: 0.25}
