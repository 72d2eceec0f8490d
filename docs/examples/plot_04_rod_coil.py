"""
The rod coil: r = 2, α = 0.5, T = 6
===================================

The paper's Figure ``fig:typical``: the rod model a(u) = 1/(4π²(1 + u²)^{5/2}),
b(u) = 1/(r²(1 + u²)^{3/2}) − α(√(1 + u²) − u)/√(1 + u²) on a cylinder of radius r = 2. From
u ≡ 1 IPOPT finds a coil in self-contact with max abs(u) = 1. The centre line is
(r cos 2πx, r sin 2πx, r ζ(x)) with ζ = 2π ∫ u.
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import rodopt
import rodopt.plot
from rodopt.theory import statement_weights

r = 2.0
sol = rodopt.solve({"model": {"name": "rod", "params": {"r": r, "alpha": 0.5}},
                    "domain": {"T": 6}, "mesh": {"per_turn": 50}})
an = rodopt.check(sol)
pr = an.prediction
print(f"{sol.status} after {sol.iterations} iterations; F = {sol.energy:.7f}, max |u| = {np.abs(sol.u).max():.3g}")
print(f"{an.atoms.shape[0]} atoms; G = {an.G:.5f}, P = {pr.P}, p = {pr.p:.4f}; checks passed: {an.passed}")

# %%
# The rod's G is about 1/2, not 1: the measured weights follow the proof's formulas
# a_i = g1 (1 − i/P), b_i = g1 (i + 1)/P, not the misprinted ones of the theorem's statement.
print("position  measured  proof     statement")
for (z, w, _), (_, wp), ws in zip(an.atoms, pr.atoms, statement_weights(pr)):
    print(f"{z:8.4f}  {w:8.5f}  {wp:8.5f}  {ws:9.5f}")

# %%
# The centre line on its cylinder, with the two points of each contact (x and x + 1) marked.
# Turns in contact have equal ζ in the model, which scales the rod's thickness out; a
# thickness of 0.3 r per turn is added to the height so that the turns can be told apart.
x = np.linspace(0, sol.T, 1500)


def height(s):
    return r * 2 * np.pi * np.interp(s, sol.x, sol.zeta) + 0.3 * r * s


fig = plt.figure(figsize=(10, 4.5), layout="constrained")
ax = fig.add_subplot(1, 2, 1, projection="3d")
th, zz = np.meshgrid(np.linspace(0, 2 * np.pi, 60), [height(x).min(), height(x).max()])
ax.plot_surface(0.98 * r * np.cos(th), 0.98 * r * np.sin(th), zz, color="0.8", alpha=0.25, linewidth=0)
ax.plot(r * np.cos(2 * np.pi * x), r * np.sin(2 * np.pi * x), height(x), color="C0")
for off, colour in ((0.0, "C3"), (1.0, "C1")):
    xa = an.atoms[:, 0] + off
    ax.scatter(r * np.cos(2 * np.pi * xa), r * np.sin(2 * np.pi * xa), height(xa), color=colour, s=14,
               depthshade=False)
ax.view_init(elev=12, azim=-60)
ax.set_axis_off()
ax.set_title("centre line (thickness 0.3 r per turn added)", fontsize=9)
# u and the contact force have different units: u on the left axis, f on the right one.
ax2 = fig.add_subplot(1, 2, 2)
ax2.plot(sol.x, sol.u, color="C2", label="u = dζ/dψ (left axis)")
ax2.axvspan(an.x0, an.x1 + 1, color="0.92", zorder=0, label="support of g: [x0, x1 + 1]")
ax2.set_xlabel("x (turns)")
ax2.set_ylabel("u = dζ/dψ", color="C2")
ax_f = ax2.twinx()
ax_f.stem(an.atoms[:, 0], an.atoms[:, 1], basefmt=" ", linefmt="C3-", markerfmt="C3o",
          label="f, atom weights (right axis)")
ax_f.set_ylabel("contact force f (atom weight)", color="C3")
ax_f.set_ylim(0, 1.15 * an.atoms[:, 1].max())
handles = ax2.get_legend_handles_labels()[0] + ax_f.get_legend_handles_labels()[0]
ax2.legend(handles=handles, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
plt.show()

# %%
# The same figure as the command line draws it (``rodopt plot DIR --3d``), through
# ``rodopt.plot.plot_3d``, which writes PNG and PDF files.
with tempfile.TemporaryDirectory() as tmp:
    rodopt.plot.plot_3d(sol, an, Path(tmp) / "rod3d")
    img = plt.imread(Path(tmp) / "rod3d.png")
fig, ax = plt.subplots(figsize=(10, 4.2), layout="constrained")
ax.imshow(img)
ax.set_axis_off()
plt.show()
