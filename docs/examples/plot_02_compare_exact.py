"""
Direct transcription against the exact solution
===============================================

The paper's Figure ``fig:compare`` at T = 4.91635: the direct solution (IPOPT on the
transcription) against the simple model's exact constrained minimizer from
``rodopt.exact.exact_simple`` (piecewise cosh/sinh joined C¹, certified by f ≥ 0, B ≥ 0 and
B = 0 at the atoms).
"""

import matplotlib.pyplot as plt
import numpy as np

import rodopt
from rodopt.exact import exact_simple

T = 4.91635
ex = exact_simple(T)
sol = rodopt.solve({"domain": {"T": T}, "mesh": {"per_turn": 50}})
an = rodopt.check(sol)

print(f"regime: {ex.regime}; x0 exact {ex.x0:.6f}, direct {an.x0:.6f}")
print(f"energy exact {ex.energy:.10f}, direct {sol.energy:.10f}, difference {sol.energy - ex.energy:.2e}")
print(f"max |u_direct - u_exact| at the nodes: {np.abs(sol.u - ex.u(sol.x)).max():.2e}")
print("atoms (position, weight), exact / direct:")
for (z, w), (zd, wd, _) in zip(ex.atoms, an.atoms):
    print(f"  {z:.5f} {w:.5f}  /  {zd:.5f} {wd:.5f}")

# %%
# u, and the error along x. The direct error is O(h²) in the energy and O(h) in the atoms.
xf = np.linspace(0, T, 2000)
fig, (ax, ax_e) = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5), layout="constrained",
                               gridspec_kw={"height_ratios": [2, 1]})
ax.plot(xf, ex.u(xf), color="0.2", label="exact")
ax.plot(sol.x[::4], sol.u[::4], "o", mfc="none", color="C0", ms=4, label="direct, 50 per turn (every 4th node)")
for z, w in ex.atoms:
    ax.axvline(z, color="C3", lw=0.6, ls=":")
ax.set_ylabel("u")
ax.set_title(f"T = {T}: {len(ex.atoms)} atoms (dotted)")
ax.legend(fontsize=8)
ax_e.plot(sol.x, sol.u - ex.u(sol.x), color="C0")
ax_e.set_ylabel("u_direct − u_exact")
ax_e.set_xlabel("x (turns)")
plt.show()
