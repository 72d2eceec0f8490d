"""
The double well: bifurcations in both readings of the constraint
================================================================

The paper's section 8 (``configs/double-well.yaml``): a = 1 and b(u) = α(1 − u²)² on one turn,
T = 1, with u(0) = u(1) = 0 and the single window ∫₀¹ u. The trivial solution u ≡ 0 solves the
Euler–Lagrange equation for every α; its second variation ∫ 2v'² − 4αv² loses positivity on
sin kπx at α_k = (kπ)²/2. The constraint can be read two ways:

* ``constraint.kind: '>='`` — ∫₀¹ u ≥ 0, the rod's own inequality;
* ``constraint.kind: '='`` — ∫₀¹ u = 0, the reading the paper's Poincaré argument uses.

Here both are continued in α from 1 to 60 on a coarse mesh (40 nodes per turn) with
``rodopt.api.continue_branch`` — the same as
``rodopt continue configs/double-well.yaml --param model.params.alpha --from 1 --to 60`` —
switching onto every branch that bifurcates, and drawn with
``rodopt.plot.figure_bifurcation``. ``tests/test_continue_cli.py`` runs this file and pins its
numbers against the discrete closed forms.
"""

# %%
# Continue both readings
# ----------------------
# Each run solves u ≡ 0 at α = 1 with IPOPT, then follows the branch with exact windows,
# locating the bifurcation points (an eigenvalue of the second variation on the critical
# cone crossing zero) and switching onto the new branches (at most five in all).
import matplotlib.pyplot as plt
import numpy as np

from rodopt.api import continue_branch
from rodopt.continuation import ContinuationOptions, mirror_class
from rodopt.plot import figure_bifurcation

base = {"model": {"name": "double-well", "params": {"alpha": 1}},
        "domain": {"T": 1, "u_left": 0, "u_right": 0}, "mesh": {"per_turn": 40}}
options = ContinuationOptions(ds=0.2, ds_max=2.0)
runs = {}
for kind in (">=", "="):
    cfg = {**base, "constraint": {"kind": kind}}
    runs[kind] = continue_branch(cfg, "model.params.alpha", 1, 60, max_branches=5, options=options)
    print(f"reading '{kind}': {len(runs[kind].result.branches)} branches, {len(runs[kind].rows)} points")
    for s in runs[kind].special_points:
        print(f"  {s['type']} at alpha = {s['param']:.6f} (± {s['error']:.0e}), {s['symmetry']} mode "
              f"on {s['space']}, branch {s['branch']} -> {s['switched']}")

# %%
# With h = 1/40 the discrete thresholds on sin kπx are α_k,h = (3/h²)(1 − cos kπh)/(2 + cos kπh):
# 4.9373, 19.7798 and 44.6191 (against π²/2, 2π², 9π²/2 = 4.9348, 19.7392, 44.4132). The fourth
# point of the '>=' reading, 40.5686, is the symmetric mode of the face ∫v = 0: the discrete value
# of k²/2 = 40.3815 with tan(k/2) = k/2, the paper's 2/c.
#
# The branches at α = 60
# ----------------------
# Energy, stability on the critical cone, Morse index and the mirror class of u under
# x → 1 − x: which branch is the minimizer?
for kind, run in runs.items():
    res = run.result
    x = res.mesh.x
    print(f"reading '{kind}':")
    for b in res.branches:
        p = b.points[-1]
        cls = mirror_class(x, np.zeros(x.size), p.u) or "trivial"
        print(f"  branch {b.id}: F = {p.energy:9.4f}  {'stable  ' if p.stable else 'unstable'}  "
              f"Morse index {p.morse_index}  {cls}")

# %%
# In the '>=' reading the trivial branch is unstable past α₁: its window is weakly active (B = 0,
# f = 0), so the critical cone is the half-space ∫v ≥ 0, which contains sin πx. Only the half
# u ≈ +ε sin πx is feasible (a one-sided bifurcation), and this symmetric bump is the lowest
# branch and stable all the way: **no symmetry breaking**. In the '=' reading sin πx is
# excluded, the trivial branch stays stable up to α₂ = 2π², and there the antisymmetric
# branch takes over as the stable, lowest one: **symmetry breaks at 2π² ≈ 19.74**, below the
# paper's sufficient window (16π²/5, 2/c] = (31.58, 40.38], which lies inside the range where
# the antisymmetric branch is the minimizer found.
#
# The bifurcation diagrams
# ------------------------
# AUTO's convention: stable solid, unstable dashed, bifurcation points ``BP``. Left max ``|u|``
# (the two halves ±u of a pitchfork coincide), right the energy.
fig, axes = plt.subplots(2, 2, figsize=(10, 8), layout="constrained")
for row, (kind, run) in zip(axes, runs.items()):
    figure_bifurcation(run, "u_max_abs", ax=row[0])
    figure_bifurcation(run, "energy", ax=row[1])
    for ax in row:
        ax.set_title(f"∫u {'≥' if kind == '>=' else '='} 0: " + ax.get_title(), fontsize=8)
plt.show()
