# The simple model of the paper's section 9: a = 1/2, b = (u+1)^2/2, u(0) = u(T) = 1.
# At T = 20 the rod touches itself on a contact interval of about 16.4 turns.
model:
  name: simple
domain:
  T: 20
constraint:
  kind: ">="
mesh:
  per_turn: 100
