"""
x0(T) and F − T/2 against T
===========================

The paper's Figures ``fig:x0t`` and ``fig:FvsT`` for the simple model, from the exact solution
(milliseconds per T) with a few direct solves on top. As T grows the first contact point x0
tends to ln(2 + √3) ≈ 1.31696 and F − T/2 oscillates towards 2√3 − ln(2 + √3) ≈ 2.147144. (The
paper's text says the limit is 1; see the Theory page.)
"""

import matplotlib.pyplot as plt
import numpy as np

import rodopt
from rodopt.exact import exact_simple, regime_thresholds

LN = np.log(2 + np.sqrt(3))
LIMIT = 2 * np.sqrt(3) - LN
t_contact, t_interval = regime_thresholds()
print(f"contact starts at T = {t_contact:.6f}; the single point becomes an interval at T = {t_interval:.6f}")

# up to T = 24 here, to keep the gallery fast; `python benchmarks/paper.py` draws T ≤ 40
Ts = np.arange(2.9, 24.0001, 0.1)
exact = [exact_simple(T) for T in Ts]
x0 = np.array([e.x0 for e in exact])          # NaN without contact
F = np.array([e.energy for e in exact])

# %%
# A few direct solves (40 per turn) on top of the exact curves.
T_direct = [4, 8, 16, 24]
direct = []
for T in T_direct:
    sol = rodopt.solve({"domain": {"T": T}, "mesh": {"per_turn": 40}})
    an = rodopt.check(sol)
    direct.append((T, an.x0, sol.energy))
    print(f"T = {T:>2}: x0 = {an.x0:.5f} (exact {exact_simple(T).x0:.5f}), "
          f"F − T/2 = {sol.energy - T / 2:.6f} (exact {exact_simple(T).energy - T / 2:.6f})")
direct = np.array(direct)

fig, (ax_x, ax_F) = plt.subplots(2, 1, sharex=True, figsize=(8, 6), layout="constrained")
ax_x.plot(Ts, x0, color="C0", label="exact")
ax_x.plot(direct[:, 0], direct[:, 1], "o", mfc="none", color="C3", label="direct, 40 per turn")
ax_x.axhline(LN, color="0.5", ls=":", label="ln(2+√3)")
ax_x.set_ylabel("x0")
ax_x.legend(fontsize=8)
ax_F.plot(Ts, F - Ts / 2, color="C0", label="exact")
ax_F.plot(direct[:, 0], direct[:, 2] - direct[:, 0] / 2, "o", mfc="none", color="C3", label="direct")
ax_F.axhline(LIMIT, color="0.5", ls=":", label="2√3 − ln(2+√3)")
ax_F.set_ylabel("F − T/2")
ax_F.set_xlabel("T")
ax_F.legend(fontsize=8)
for ax in (ax_x, ax_F):
    ax.axvline(t_contact, color="0.8", lw=0.8)
    ax.axvline(t_interval, color="0.8", lw=0.8)

# %%
# Zoom: the oscillation of F − T/2
# --------------------------------
# F − T/2 stays below its limit and oscillates with period one in T, because the contact
# interval gains a turn (P → P + 1) once per unit of T, near T = 1 + 2 ln(2 + √3) + k (grey
# lines): the maxima sit there, where the contact interval has a whole number of turns, and
# the amplitude decays slowly as T grows.
Tz = np.linspace(8, 12, 161)
Fz = np.array([exact_simple(T).energy for T in Tz]) - Tz / 2
fig, ax = plt.subplots(figsize=(8, 3.4), layout="constrained")
ax.plot(Tz, Fz - LIMIT, color="C0")
for k in range(20):
    t = 1 + 2 * LN + k
    if Tz[0] <= t <= Tz[-1]:
        ax.axvline(t, color="0.8", lw=0.8)
ax.set_xlabel("T")
ax.set_ylabel("F − T/2 − (2√3 − ln(2+√3))")
ax.set_title("exact solution; grey: T = 1 + 2 ln(2+√3) + k, where P changes")
plt.show()
