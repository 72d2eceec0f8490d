# The double well of the paper's section 8 (symmetry breaking): a = 1, b = alpha (1 - u^2)^2
# on [0, 1] with u(0) = u(1) = 0 and the single window  int_0^1 u >= 0.
model:
  name: double-well
  params: {alpha: 35}
domain:
  T: 1
  u_left: 0
  u_right: 0
mesh:
  per_turn: 200
