# The rod model with the paper's parameters r = 1, alpha = 1/(2 pi).  Nonconvex: from u = 1
# IPOPT reaches a nearly axial rod (u near 18.8, a local minimum of b) without contact.
model:
  name: rod
  params: {r: 1.0, alpha: 0.15915494309189535}
domain:
  T: 6
mesh:
  per_turn: 100
