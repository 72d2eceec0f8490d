# Where contact begins in the plane of two parameters: the custom model a = 1/2,
# b = k (u+1)^2/2 on T = 3 turns with both end values 4 (no contact there).  Lowering the end
# values brings the rod into contact; `rodopt continue configs/onset.yaml --event onset
# --param domain.ends --to 0 --param2 model.params.k --from2 0.5 --to2 2` follows that onset
# as k runs over [0.5, 2].  A coarse mesh (10 per turn): the curve is the mesh problem's.
model:
  name: custom
  params: {k: 1}
  a: "1/2"
  b: "k*(u+1)^2/2"
domain:
  T: 3
  u_left: 4
  u_right: 4
mesh:
  per_turn: 10
