"""
The simple model at T = 20: g, f and u
======================================

The paper's Figure ``fig:fg``: the contact force f of a constrained minimizer is a train of
Dirac deltas, g(x) = ∫_{x−1}^x f is piecewise constant with two values g1 < g2 on the contact
set, and u solves the Euler–Lagrange equation with g as its right-hand side.

The simple model has a = 1/2 and b = (u + 1)²/2, with u(0) = u(T) = 1.
"""

# %%
# Solve and check
# ---------------
# ``rodopt.solve`` takes a config dict (or a YAML path); ``rodopt.check`` polishes the
# window multipliers into the discrete problem's own KKT multipliers, groups them into
# atoms and holds the paper's structure theorem against them.
import matplotlib.pyplot as plt
import numpy as np

import rodopt

sol = rodopt.solve({"model": {"name": "simple"}, "domain": {"T": 20}, "mesh": {"per_turn": 50}})
an = rodopt.check(sol)
pr = an.prediction
print(f"{sol.status} after {sol.iterations} iterations, energy F = {sol.energy:.9f}")
print(f"contact interval [x0, x1] = [{an.x0:.5f}, {an.x1:.5f}], G = {an.G:.6f}")
print(f"theorem: case {pr.case}, P = {pr.P}, p = {pr.p:.4f}, g1 = {pr.g1:.5f}, g2 = {pr.g2:.5f}")
print(f"{an.atoms.shape[0]} atoms measured, {pr.atoms.shape[0]} predicted; all checks passed: {an.passed}")

# %%
# The checks: each has the measured error and a tolerance that scales with h = 1/per_turn.
for name, c in an.theory.items():
    print(f"{name:<30} error {c.error:.2e}  tolerance {c.tolerance:.1e}  {'pass' if c.passed else 'FAIL'}")

# %%
# g, f and u
# ----------
# g is constant on each cell of the mesh (``an.g``); f is drawn as stems at the atoms
# (weights, not densities), the theorem's predicted atoms as open circles. The grey band
# is [x0, x1 + 1], the support of g.
fig, (ax_g, ax_f, ax_u) = plt.subplots(3, 1, sharex=True, figsize=(8, 7), layout="constrained")
ax_g.stairs(an.g, sol.x, color="C0")
ax_g.set_ylabel("g")
ax_g.set_title(f"simple model, T = {sol.T:g}: {an.atoms.shape[0]} atoms")
ax_f.stem(an.atoms[:, 0], an.atoms[:, 1], basefmt=" ", label="measured (polished multipliers)")
ax_f.plot(pr.atoms[:, 0], pr.atoms[:, 1], "o", mfc="none", color="C3", label="theorem")
ax_f.set_ylabel("f (atom weights)")
ax_f.legend(fontsize=8, loc="upper center")
ax_u.plot(sol.x, sol.u, color="C2")
ax_u.axhline(0, color="0.7", lw=0.8)
ax_u.set_ylabel("u")
ax_u.set_xlabel("x (turns)")
for ax in (ax_g, ax_f, ax_u):
    ax.axvspan(an.x0, an.x1 + 1, color="0.92", zorder=0)

# %%
# The weights are linear in the turn number: a_i = g1 (1 − i/P) at X_i = x0 + i decreases
# from g1 at the left end, b_i = g1 (i + 1)/P at Y_i = x0 + p + i increases towards the
# right end. The window integrals B(u) vanish on the contact interval.
fig, (ax_w, ax_b) = plt.subplots(1, 2, figsize=(9, 3.4), layout="constrained")
d = (an.atoms[:, 0] - an.x0) % 1                      # X atoms at d = 0, Y atoms at d = p
X = np.minimum(d, 1 - d) < np.abs(d - pr.p)
ax_w.plot(an.atoms[X, 0], an.atoms[X, 1], "o", label="X family, x0 + i")
ax_w.plot(an.atoms[~X, 0], an.atoms[~X, 1], "s", label="Y family, x0 + p + i")
ax_w.set_xlabel("atom position")
ax_w.set_ylabel("weight")
ax_w.legend(fontsize=8)
ax_b.semilogy(sol.window_start, np.maximum(sol.B, 1e-12), color="C0")
ax_b.set_xlabel("window start x")
ax_b.set_ylabel("B(u)(x), floored at 1e-12")
plt.show()
