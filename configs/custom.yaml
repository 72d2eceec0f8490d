# A custom model with a parameter: the simple model's rod made k = 2 times stiffer in b,
# a = 1/2, b = k (u+1)^2/2, on T = 10 turns.  Convex and coercive (found symbolically:
# a constant > 0, b'' = k > 0), so IPOPT runs Mehrotra's method and the minimizer is
# unique; b pulls u towards -1, so the rod touches itself on a contact interval.
model:
  name: custom
  params: {k: 2}
  a: "1/2"
  b: "k*(u+1)^2/2"
domain:
  T: 10
mesh:
  per_turn: 100
