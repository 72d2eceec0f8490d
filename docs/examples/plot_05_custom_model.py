"""
A custom model with a parameter
===============================

Any a(u) > 0 and b(u) can be given as expressions in ``u`` and named parameters (``+ - * / ^``,
parentheses, ``sqrt exp log sin cos tanh abs``, ``pi``); they are parsed, never ``eval``-ed,
and differentiated by CasADi. Here b(u) = k (u + 1)²/2 with a = 1/2: k = 1 is the simple model.

The same model in YAML::

    model:
      name: custom
      params: {k: 2}
      a: "1/2"
      b: "k*(u+1)^2/2"
    domain:
      T: 10
"""

import matplotlib.pyplot as plt

import rodopt

results = {}
for k in (1, 2, 4):
    cfg = {"model": {"name": "custom", "params": {"k": k}, "a": "1/2", "b": "k*(u+1)^2/2"},
           "domain": {"T": 10}, "mesh": {"per_turn": 50}}
    sol = rodopt.solve(cfg)
    an = rodopt.check(sol)
    results[k] = (sol, an)
    print(f"k = {k}: F = {sol.energy:.6f}, {an.atoms.shape[0]} atoms, x0 = {an.x0:.4f}, "
          f"G = {an.G:.4f}, checks passed: {an.passed}")

# %%
# A stiffer b pulls u down to −1 faster: the contact interval starts earlier and G, the force
# per turn on it, grows with k (the Euler–Lagrange equation −u'' + k (u + 1) = g with u ≈ 0
# on the contact set gives g ≈ k).
# u of the three k share one panel (each its own line style: they meet on the contact set,
# where u ≈ 0); the atoms, at nearly the same positions for each k, get a panel per k.
styles = {1: "-", 2: "--", 4: ":"}
fig, axes = plt.subplots(1 + len(results), 1, sharex=True, figsize=(8, 7.5), layout="constrained",
                         gridspec_kw={"height_ratios": [2] + [1] * len(results)})
ax_u = axes[0]
for n, (k, (sol, an)) in enumerate(results.items()):
    ax_u.plot(sol.x, sol.u, ls=styles[k], color=f"C{n}", lw=1.6, label=f"k = {k}: x0 = {an.x0:.3f}")
    ax_f = axes[1 + n]
    ax_f.stem(an.atoms[:, 0], an.atoms[:, 1], basefmt=" ", linefmt=f"C{n}-", markerfmt=f"C{n}o")
    ax_f.set_ylabel(f"f, k = {k}\n(atom weights)", fontsize=8)
    ax_f.text(0.99, 0.8, f"{an.atoms.shape[0]} atoms, G = {an.G:.3f}", transform=ax_f.transAxes, ha="right",
              fontsize=8)
ax_u.axhline(0, color="0.7", lw=0.8)
ax_u.set_ylabel("u")
ax_u.legend(fontsize=8)
axes[-1].set_xlabel("x (turns)")
plt.show()
