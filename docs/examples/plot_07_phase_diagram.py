"""
The phase diagram of contact: where contact sets in and how its structure changes
=================================================================================

The simple model with the potential scaled by a parameter k: a(u) = 1/2 and
b(u) = k(u + 1)²/2 on T = 3 (a custom model), with equal end values u(0) = u(T) = c. For
large c the rod does not touch itself; as c decreases, contact sets in at a single point
(the onset), the point opens into an interval (P = 1), and the interval grows until its P
changes to 2. Each of these events is traced in the (k, c) plane with
``rodopt.api.trace_event`` — the same as ::

    rodopt continue k.yaml --event onset --param domain.ends --param2 model.params.k \\
        --from 4 --to 0 --from2 0.5 --to2 2 --out onset

— and the plane is labelled by the contact structure of the solutions on a grid with
``rodopt.plot.figure_phase``. All three curves are known in closed form (derived below);
``tests/test_trace_cli.py`` runs this file and pins its numbers against them.
"""

# %%
# The three curves
# ----------------
# Without contact, −u'' + k(u + 1) = 0 with u = c at both ends gives
# u = −1 + (c + 1) cosh(√k (x − T/2))/cosh(√k T/2), convex and symmetric, so the centre window
# [1, 2] closes first: its integral vanishes at
#
# .. math:: c^*(k) = \frac{\sqrt k \cosh(\sqrt k\, T/2)}{2 \sinh(\sqrt k / 2)} - 1 .
#
# In contact on [x0, T − x0] (length L = T − 1 − 2 x0), g = 0 on [0, x0] with u(x0) = u'(x0) = 0,
# so u = −1 + cosh(√k (x − x0)) there and c = cosh(√k (T − 1 − L)/2) − 1: L = 0 is the point →
# interval curve, L = 1 the P: 1 → 2 curve. The onset is traced by its extended system
# (the KKT system and B_j = 0: Newton in the plane), the structure changes by re-location per k.
import math

import matplotlib.pyplot as plt
import numpy as np

from rodopt.api import trace_event
from rodopt.plot import figure_phase
from rodopt.twoparam import CurveOptions

T = 3.0
config = {"model": {"name": "custom", "params": {"k": 1.0}, "a": "1/2", "b": "k*(u+1)^2/2"},
          "domain": {"T": T}, "mesh": {"per_turn": 10}}
K_RANGE = (0.5, 2.0)


def onset(k):
    r = math.sqrt(k)
    return r * math.cosh(r * T / 2) / (2 * math.sinh(r / 2)) - 1


def structure(k, length):
    return math.cosh(math.sqrt(k) * (T - 1 - length) / 2) - 1


coarse = CurveOptions(ds=0.25, ds_max=0.25)
runs = {
    "onset": trace_event(config, "onset", "domain.ends", "model.params.k", K_RANGE, range=(4.0, 0.0)),
    "interval": trace_event(config, "interval", "domain.ends", "model.params.k", K_RANGE, range=(0.9, 0.0),
                            options=coarse),
    "p-change": trace_event(config, "p-change", "domain.ends", "model.params.k", K_RANGE, range=(0.3, -0.5),
                            options=coarse),
}
reference = {"onset": onset, "interval": lambda k: structure(k, 0), "p-change": lambda k: structure(k, 1)}
h = T / (10 * T)                       # per_turn = 10 nodes per unit length: h = 0.1
rows = []
for name, run in runs.items():
    c = run.curve
    print(f"{name}: {len(c)} points ({c.method}), stated error <= {c.error.max():.0e}, "
          f"cost {int(c.cost.sum())}")
    for k in (0.5, 1.0, 2.0):
        traced, exact = c.lam_at(k), reference[name](k)
        rows.append((name, k, traced, exact))
        print(f"  k = {k:3.1f}: c = {traced:.6f}, closed form {exact:.6f}, difference {traced - exact:+.2e}")

# %%
# The discrete onset sits C(k) h² below the continuum's (P1 elements, h = 0.1 here); the
# structure curves converge at first order in h: the discrete contact force resolves an
# interval only once its atoms are a few h apart.
#
# The phase diagram
# -----------------
# A 15 × 7 grid of (k, c), each point solved (active-set Newton from its neighbour) and
# labelled by its contact structure; the traced curves over it, and the closed-form onset
# c*(k) dashed on top.
fig, ax = plt.subplots(figsize=(7, 5))
figure_phase(list(runs.values()), lam_range=(0.0, 3.5), mu_range=K_RANGE, n_lam=15, n_mu=7, ax=ax)
diagram = fig.phase_diagram
ks = np.linspace(*K_RANGE, 60)
(closed,) = ax.plot(ks, [onset(k) for k in ks], "k--", lw=1, label="c*(k), closed form", gid="closed form")
legend = ax.get_legend()
handles = list(getattr(legend, "legend_handles", None) or legend.legendHandles)
ax.legend(handles=handles + [closed], fontsize=7, loc="upper left")
print("regions:", ", ".join(diagram.regions), f"({diagram.solves} solves)")
probes = {(1.0, 3.0): None, (1.0, 1.0): None, (1.0, 0.25): None, (1.0, 0.0): None}
for (k, c) in probes:
    j = int(np.argmin(abs(diagram.mu - k)))
    i = int(np.argmin(abs(diagram.lam - c)))
    probes[(k, c)] = str(diagram.labels[i, j])
    print(f"  (k, c) = ({diagram.mu[j]:.2f}, {diagram.lam[i]:.2f}): {probes[(k, c)]}")

plt.show()
