# The Bratu problem -u'' = lam e^u on [0, 1], u(0) = u(1) = 0, as Problem (A): a = 1 and
# b = -2 lam e^u (the Euler-Lagrange equation of the integral of u'^2 - 2 lam e^u).  Its branch of
# solutions turns back at a fold near lam = 3.51 (3.5138 for the continuum); u > 0, so the windows
# (of length 1/2 here, so that there are some) never close.  `rodopt continue configs/bratu.yaml
# --param model.params.lam --from 0.5 --to 4` follows it round the fold.
model:
  name: custom
  params: {lam: 0.5}
  a: "1"
  b: "-2*lam*exp(u)"
domain:
  T: 1
  u_left: 0
  u_right: 0
constraint:
  window: 0.5
mesh:
  per_turn: 20
