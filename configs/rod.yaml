# The rod model with r = 2, alpha = 0.5 on T = 6 turns: from u = 1 IPOPT finds a clean coil
# in self-contact (|u| <= 1).  The rod model is not coercive (a(u) ~ |u|^-5): other starts
# can reach escaping states, see the README.
model:
  name: rod
  params: {r: 2.0, alpha: 0.5}
domain:
  T: 6
mesh:
  per_turn: 100
