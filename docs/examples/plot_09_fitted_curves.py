"""
Contact curves in the (c, T) plane on the structure-fitted system
=================================================================

The family a = ½, b = (u + c)²/2 with ends 1 is the simple model with end value 1/c, scaled
(u = c v), so its structure changes have closed forms: contact sets in at
T = 2 arccosh(2 (1 + c) sinh(½) / c), the contact point becomes an interval at
1 + 2 arccosh(1 + 1/c), and P changes from 1 to 2 at 2 + 2 arccosh(1 + 1/c).  Each curve is
traced with T as an unknown (:func:`rodopt.fitted_curves.trace_fitted_event`: the event located
along T at c = 1, then one fitted event solve per point along c, and the same at half the
resolution for the error estimate), the phase diagram of the family drawn from its curves.
"""

# %%
# Three curves at 50 nodes per turn
# ---------------------------------
import matplotlib.pyplot as plt
import numpy as np

from rodopt import Problem, make_mesh, make_model
from rodopt.fitted_curves import trace_fitted_event


def at(c, T):
    return Problem(make_model("custom", {"c": c}, a="1/2", b="(u+c)^2/2"), make_mesh(T, 50), 1.0, 1.0)


closed = {"onset": lambda c: 2 * np.arccosh(2 * (1 + c) * np.sinh(0.5) / c),
          "interval": lambda c: 1 + 2 * np.arccosh(1 + 1 / c),
          "p-change": lambda c: 2 + 2 * np.arccosh(1 + 1 / c)}
curves = {ev: trace_fitted_event(at, ev, (0.5, 2.0), (1.5, 8.0), 1.0, 1.5, 8.0, key2="c") for ev in closed}
for ev, cu in curves.items():
    err = np.abs(cu.lam - closed[ev](cu.mu))
    print(f"{ev:<9} {len(cu)} points: largest error {err.max():.1e} (estimate {cu.error.max():.1e}), "
          f"Richardson's value {np.abs(cu.extra['T_richardson'] - closed[ev](cu.mu)).max():.1e}")

# %%
# The phase diagram, and each curve's error against its closed form
# ------------------------------------------------------------------
c = np.linspace(0.5, 2.0, 200)
fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
labels = {"onset": "onset of contact", "interval": "point → interval", "p-change": "P 1 → 2"}
for k, (ev, cu) in enumerate(curves.items()):
    ax[0].plot(c, closed[ev](c), "k-", lw=0.7)
    ax[0].plot(cu.mu, cu.lam, "o", ms=3, color=f"C{k}", label=labels[ev])
    ax[1].semilogy(cu.mu, np.abs(cu.lam - closed[ev](cu.mu)), "o-", ms=3, color=f"C{k}", label=labels[ev])
    ax[1].semilogy(cu.mu, cu.error, ":", color=f"C{k}")
ax[0].fill_between(c, 0, closed["onset"](c), color="0.92")
for x, y, words in ((1.6, 1.9, "no contact"), (1.6, 2.65, "a point"), (1.6, 3.55, "interval, P = 1"),
                    (1.6, 4.6, "interval, P = 2")):
    ax[0].text(x, y, words, ha="center")
ax[0].set(xlabel="c", ylabel="T", ylim=(1.5, 6.0), title="closed forms (lines), fitted curves (dots)")
ax[1].set(xlabel="c", ylabel="|T − closed form|", title="error (solid) and estimate (dotted), 50 per turn")
ax[0].legend(loc="upper left", fontsize=8)
ax[1].legend(fontsize=8)
fig.tight_layout()
plt.show()
