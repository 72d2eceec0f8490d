"""Two-parameter continuation of a fold, a bifurcation point or a contact event, and the phase diagram.

What.  A family ``problem_at2(λ, μ) -> Problem`` on one fixed mesh has, at each μ, special points
along λ (:func:`rodopt.continuation.follow_branch`): folds, bifurcation points, contact events.
:func:`trace_special_point` locates the special point of a given kind along λ at μ = μ₀, then
follows it as μ runs over a range: the curve λ*(μ) in the (μ, λ) plane, an :class:`EventCurve`
whose :meth:`EventCurve.table` has the columns named by the two parameters' keys.
:func:`phase_diagram` labels the plane by the contact structure of the solutions (none, a
single point, an interval with its P), for a figure with the curves drawn over it.

How (``method='extended'``, the default where it applies).  On a piece of branch with a fixed
set A of closed windows the KKT points are the zeros of

    G(y, λ, μ) = [ ∂F_h/∂u at the free nodes − W_Aᵀ f ;  W_A u ],     y = (v, f_A),

(as in :mod:`rodopt.continuation`), with K = ∂G/∂y the KKT matrix [[H_ff, −W_Aᵀ], [W_A, 0]].  A
special point adds conditions to G = 0 that fix λ at each μ: with (λ, μ) both free the extended
system has one unknown more than equations, and its solutions form a curve.

- Fold: G = 0, K φ = 0, ⟨ℓ, φ⟩ = 1 in (y, φ, λ, μ) (the Moore–Spence system; ℓ is the
  mass-weighted critical mode of the located fold).
- Event: G = 0 and B_j(u) = 0 for the window j that closes (j ∉ A), or f_j = 0 for the window
  that opens (j ∈ A), in (y, λ, μ).
- Bifurcation: the fold system with y in Fix(S) and φ in Fix(−S), S the symmetry the critical
  mode breaks (x → T − x, u → −u, or both), found by testing that G is S-equivariant, the point
  S-even and the mode S-odd.  At a symmetry-breaking pitchfork the unrestricted system is
  singular (the bifurcating branch makes the zero set of G a cross); restricted, it is regular
  (Werner and Spence).

Each system is solved by Newton's method (sparse LU; K exact from CasADi's Hessian; the
derivatives in λ and μ by forward and the third derivative D³F_h[φ] by central differences,
which affect the rate of Newton only, not the point it converges to), continued by pseudo-arclength
in the (λ, μ) plane: the tangent is the null vector of the Jacobian bordered by the previous
tangent, the predictor a step along it, and the corrector holds
(Δλ/Λ) t_λ + (Δμ/M) t_μ = Δs, Λ and M the widths of the two ranges.  So the curve can turn back
in μ (a cusp) and go on.  The step grows by :attr:`CurveOptions.grow` after a quick
convergence, halves after a failure, a sharp turn or a point that is no KKT point of the
problem.  Why this and not a re-location per μ: each curve point costs a few Newton
iterations on a system twice the size of the point (fold) or one row larger (event), where a
re-location costs a short branch (tens of corrector solves) and a secant search; and the point
is a root of a smooth system, so its error is Newton's, not a bracket's.

- The stated error of each point is the λ-component of the next Newton correction with μ held
  at its recorded value (at quadratic convergence an estimate of the remaining distance from
  the discrete λ*_h(μ)); a point is accepted when it is below :attr:`CurveOptions.locate_tol`.
  The discrete λ*_h differs from the continuum's λ* by the discretization error (O(h²) for
  the smooth special points of rodopt's P1 transcription).
- Every accepted point is checked as a KKT point of the whole problem: every window outside A
  open (B ≥ −tolerance), every multiplier of A non-negative.  For the onset a window other than
  j that closes takes over (the onset curve is the envelope of the windows' crossing curves);
  for the others the curve ends there ("the active set changes").

``method='relocate'`` (and the fallback: a bifurcation without a symmetry it breaks, the
structure events ``'interval'`` and ``'p-change'``): per μ, the special point is located
again, seeded by the previous curve point — a secant predictor in μ for λ*, then a short
:func:`~rodopt.continuation.follow_branch` window in λ around it (folds, bifurcations), or
for a change of contact structure a bracket around the prediction bisected in λ (each trial
an active-set Newton solve warm-started from the nearer end, classified by
:func:`contact_structure`).  Its cost, in corrector points and solves per curve point, is
:attr:`EventCurve.cost`; its error the location's (the λ bracket).

Events by name: ``'onset'`` is the first contact event along λ at which the branch passes
between no closed window and some (either way); ``'interval'`` where the contact structure
changes between a single point and an interval, ``'p-change'`` where the P of an interval
changes; an integer k is the k-th contact event met along λ from λ₀ (0-based).

Scope: that of :mod:`rodopt.continuation` (Problem (A) with ``'>='`` or ``'='`` windows or
none, on a fixed mesh: neither λ nor μ may be T).  Limitations:

- a fold or bifurcation curve, and an event other than the onset, ends where its active set
  changes (the special point meets a contact event: a codimension-two point that is not
  continued through); the end is located to the smallest step;
- a bifurcation that breaks no symmetry (or one of a face, with weakly active windows held,
  whose symmetry is not one of the three tried) is re-located per μ, at the cost of a short
  branch per point, and needs the corrector to find the branch again from the previous point;
- the structure events ``'interval'`` and ``'p-change'`` of the discrete problem are where
  :func:`contact_structure` changes its verdict (the atoms of the contact force a length
  resolution of a few h apart): they converge to the continuum's at first order in h;
- a curve with a point where its (λ, μ) tangent vanishes (the special point stays while
  the state moves) stops there (the arclength is measured in the plane only).
"""

from .curves import (EVENT_NAMES, KINDS, MODE_TOL, SEARCH_CHUNK, SYMMETRY_TOL, CurveOptions,  # noqa: F401
                     EventCurve, trace_special_point)
from .phase import PhaseDiagram, phase_diagram, plot_phase_diagram
from .plane import contact_structure

__all__ = ["CurveOptions", "EventCurve", "PhaseDiagram", "trace_special_point", "phase_diagram",
           "contact_structure", "plot_phase_diagram", "KINDS", "EVENT_NAMES", "SEARCH_CHUNK"]
