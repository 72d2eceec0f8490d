"""Pseudo-arclength continuation of the discrete KKT points in a scalar parameter, with exact windows.

What.  :func:`follow_branch` follows the KKT points of the discrete Problem (A) — nodal u on a
fixed shift-closed mesh, the multipliers f of the closed windows, and a scalar parameter λ that
enters the model or the end values through a caller's ``problem_at(λ) -> Problem``, or the
domain length T with a mesh for each T (:class:`DomainFamily`, cell by cell of the mesh) — through
folds, bifurcation points and contact events, and switches onto the branches that bifurcate.
Nothing is smoothed: on a piece of branch where the set 𝒜 of closed windows is fixed, the KKT
conditions

    G(v, f, λ) = [ ∂F_h/∂u (u) at the free nodes − W_𝒜ᵀ f ;  W_𝒜 u ] = 0,     u = (u_L(λ), v, u_R(λ)),

are a smooth square system (W is :func:`rodopt.mesh.window_matrix`, W u = B(u) exactly), and
the branch is its solution curve; the inequalities only decide where 𝒜 changes.

How.

- Predictor: the tangent t of the curve, from the bordered Jacobian [[G_z, G_λ], [⟨t_prev, ·⟩]]
  (whose solution has ⟨t_prev, t⟩ = 1, so the orientation follows the previous tangent).  G_z
  is the Hessian of F_h (CasADi, :func:`rodopt.kkt.energy_derivatives`) bordered by the window
  rows, G_λ a central difference in λ (problems are rebuilt by ``problem_at``).  The inner
  product weights u by the lumped mass (an L² norm that does not change with h), f and λ by 1.
- Corrector: Newton on [G; ⟨t, z − z₀⟩ − Δs] = 0.  The step grows by
  :attr:`ContinuationOptions.grow` after a quick convergence, halves after a failure or a turn of
  the tangent sharper than :attr:`ContinuationOptions.min_cos`, between ``ds_min`` and ``ds_max``.
- Contact events: a multiplier of 𝒜 crossing below zero (the window opens) or a window outside
  𝒜 whose B crosses below zero (it closes).  The first crossing is located by the Illinois
  secant on that function of the arclength (each trial a corrector solve from the last point).
  Which windows change there is decided by the rates: with dλ = ±1, (du, df) solve the
  linearized KKT system in which every window at zero is a complementarity pair (B-rate ≥ 0,
  f-rate ≥ 0, one of them 0), a small LCP solved by a primal active-set loop (one linear solve
  per round), so that degenerate events — mirror images crossing together, the whole interior
  of a contact interval closing at once, several crossings at one point — get the one
  admissible set of a convex problem; subsets of the candidates are the fallback.  The new
  tangent is oriented by complementarity (a window that closed takes force, one that opened
  opens), not by the old tangent, whose multiplier part jumps.  A point where weakly active
  windows go the wrong way at once is an event at that point, resolved the same way.  Steps
  whose event point or new point violates anything are halved, never accepted.
- Non-regular events (no active set lets every changing window go the right way): away from a
  fold (``|dλ/ds|`` > :data:`NATURAL_SLOPE` in the norm of (u, λ)) a natural-parameter step
  crosses them (:func:`natural_pass`): the certified KKT point at λ_e + δ, λ fixed, from the
  tangent's predictor (active-set rounds, the sweeps' corrector as the fallback; in T on the
  cell's mesh or carried onto the next one), accepted when it is near the predictor in u and
  energy with the old Morse index; its tangent keeps the sign of dλ/ds.  δ is halved
  :data:`NATURAL_HALVINGS` times before the branch ends.  The record is an event with
  ``passage`` ``'natural'`` and ``bracket`` (λ_e, λ_e + δ); where the branch has no continuation
  (the point stays away as δ shrinks), :attr:`ContinuationOptions.max_jump` may let it go on on
  that point (``passage`` ``'jump'``).
- Each accepted point is certified as the corrector's points are: feasibility, multiplier signs,
  complementarity and stationarity at :attr:`ContinuationOptions.tol`, with the thresholds of
  :class:`~rodopt.tolerances.Tolerances`.
- Stability (:func:`stability`): the second variation on the critical cone.  Windows with
  f > threshold are strongly active (their rows are held), windows with f ≈ 0 and B ≈ 0 weakly
  active (inequalities).  On P = null space of the strong rows: the smallest eigenvalues of the
  reduced Hessian in the lumped-mass pencil (dense up to :data:`DENSE_MAX` free nodes, else
  ARPACK shift-invert on the saddle system) and the Morse index; on L = null space of strong and
  weak rows (the cone's lineality space) the same; the minimum of the Rayleigh quotient on the
  cone {v ∈ P : W_weak v ≥ 0} by enumerating its faces when there are at most
  :attr:`ContinuationOptions.cone_enumerate` weak windows (exact up to repeated eigenvalues),
  otherwise bounded (``cone_exact`` False).  ``stable``: no direction of negative curvature in
  the cone — the Morse index is 0, or, with weakly active windows, the cone excludes every
  negative direction.
- Folds: dλ/ds changes sign along a piece with a fixed active set; located by the Illinois
  secant on dλ/ds in arclength, with the error bound max ``|dλ/ds|`` × bracket.
- Bifurcation points: the number of negative eigenvalues on P (or on L: a bifurcation in the face
  where the weak windows stay closed) changes while dλ/ds keeps its sign; located by the secant
  on that eigenvalue, with the bracket in λ as the error.  The critical mode is classified under
  x → T − x when the problem and the point are mirror symmetric (``'symmetric'``,
  ``'antisymmetric'``, None otherwise).
- Branch switching (``max_branches`` > 1): from the located point z*, the predictor z* ± ε d with
  d the critical mode (and its multipliers) made orthogonal to the old tangent, the corrector
  with the arclength row ⟨d, z − z*⟩ = ± ε, then each half followed away from z*; a half that
  violates a window or a multiplier sign is no KKT point of the problem and is dropped (a
  one-sided bifurcation at a weakly active window).  Bifurcations found on new branches are
  switched in turn while the number of branches stays below ``max_branches``.

- Continuation in T (``problem_at`` a :class:`DomainFamily`): the mesh is that of T.  For T in a
  cell (c h, (c + 1) h) of the shift-closed mesh its nodes (k h fixed, T − k h moving with T)
  keep their order and the windows their indices, so each cell is a smooth family of fixed size
  (:class:`CellFamily`, with ∂G/∂T exact from the cells' rates ±1) on which everything above
  runs unchanged.  A step towards a boundary ends at CELL_EDGE·h from it, T held there; the
  point is then carried onto the next cell's mesh (:class:`Carry`: u node by node, each node
  keeping its index; the forces pair by pair, the two windows that come together at the boundary
  swapping families) and corrected there along the carried tangent, CELL_EDGE·h beyond the
  boundary, its tangent oriented by the old one's u- and T-parts (:meth:`TContinuer.hop`).
  Windows left violated go in or out at that T (an event across the boundary), and dT/ds or the
  Morse index changing between the two points is a fold or a bifurcation there, each located to
  the width of the gap.  Each point is analysed, certified and recorded on its own mesh
  (:attr:`BranchPoint.mesh`); a T at a boundary (a start, an end of the range) is solved on its
  own mesh (the merged one) and left into the cell the tangent points to.  Near a boundary the
  small cells limit the residual's precision: Newton stops at a floor of the rounding
  (:func:`round_floor`).

- A length or shortening constraint (:class:`IntegralFamily`): its tension τ is one more unknown
  (z = [v, f, τ, λ]) and Q_h(u) − L one more equation, the Hessian that of the Lagrangian
  ∇²F_h − τ∇²Q_h, and ∇Q_h one more strongly active row of the second variation (the Morse index
  of the constrained problem).  On a fixed mesh only.

Scope: Problem (A) with ``'>='`` or ``'='`` windows or none, at most one length or shortening
constraint (not in T), no finite box, no symmetric reduction; ``problem_at`` keeps the mesh, or is a
:class:`DomainFamily` (continuation in T; there without equality windows, whose multipliers grow
without bound at each cell boundary).  A start is a :class:`~rodopt.solution.Solution`, a nodal
"""

from .options import DENSE_MAX, MAX_LOCATE, MIRROR_TOL, STRONG, ContinuationOptions, NewtonOptions, StepControl
from .records import Branch, BranchPoint, BranchState, ContinuationResult, Event, SpecialPoint, Stability
from .families import CELL_EDGE, EQUALITY_IN_T, DomainFamily, family_refusal, parameter_family
from .stability import mirror_class, stability
from .events import EVENT_TRIALS, FORK_TRIALS, NATURAL_HALVINGS, NATURAL_SHRINK, NATURAL_SLOPE  # noqa: F401
from .loop import reached_end
from .switching import follow_branch, switch_task

__all__ = ["ContinuationOptions", "Stability", "BranchPoint", "Branch", "SpecialPoint", "Event", "ContinuationResult",
           "follow_branch", "stability", "parameter_family", "mirror_class", "DENSE_MAX", "DomainFamily",
           "switch_task", "BranchState", "reached_end", "CELL_EDGE", "EQUALITY_IN_T", "family_refusal", "StepControl", "NewtonOptions", "STRONG", "MIRROR_TOL",
           "MAX_LOCATE"]
