"""
The simple model in T on the structure-fitted system
====================================================

On the uniform mesh the atoms of f hop from node to node as T moves; on the structure-fitted
mesh they are nodes that move with the solution, so a continuation in T meets the continuum's
events and nothing else: the onset of contact at 2 arccosh(4 sinh ½), the single point becoming
an interval at T_c = 1 + 2 ln(2 + √3), and P changing at T_c + k.  Each event is solved for
directly (T an unknown) and compared here with its closed form.
"""

# %%
# Follow T from 2.5 to 8 at 50 nodes per turn
# -------------------------------------------
import matplotlib.pyplot as plt
import numpy as np

import rodopt
from rodopt.exact import exact_simple, p_change_thresholds, regime_thresholds
from rodopt.fitted_continuation import follow_T

p = rodopt.Problem(rodopt.make_model("simple"), rodopt.make_mesh(2.5, 50))
br = follow_T(p, 2.5, 8.0, 0.1)
onset, tc = regime_thresholds()
exact = {"onset of contact": onset, "single point → interval": tc}
exact.update({f"P {k} → {k + 1}": T for k, T in enumerate(p_change_thresholds(6), start=1)})
print(f"{len(br.points)} points, {len(br.events)} events, {br.reason}")
for e in br.events:
    x = exact[e["event"]]
    print(f"{e['event']:<26} T = {e['T']:.7f}  closed form {x:.7f}  error {e['T'] - x:+.1e}  "
          f"(estimate {e['error']:.1e})")

# %%
# The contact set's length and first atom against the exact solution
# -------------------------------------------------------------------
pts = [q for q in br.points if q["structure"] != "none"]
T = np.array([q["T"] for q in pts])
L = np.array([q["L"] for q in pts])
x0 = np.array([q["x0"] for q in pts])
Te = np.linspace(T[0], T[-1], 400)
ex = [exact_simple(t) for t in Te]
fig, ax = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
ax[0].plot(Te, [e.L for e in ex], "k-", lw=0.8, label="exact")
ax[0].plot(T, L, ".", ms=3, label="fitted, 50 per turn")
ax[0].set_ylabel("L = x1 − x0")
ax[1].plot(Te, [e.x0 for e in ex], "k-", lw=0.8)
ax[1].plot(T, x0, ".", ms=3)
ax[1].set_ylabel("x0")
ax[1].set_xlabel("T")
for a in ax:
    for e in br.events:
        a.axvline(e["T"], color="tab:red", lw=0.5)
ax[0].legend()
fig.tight_layout()
plt.show()
