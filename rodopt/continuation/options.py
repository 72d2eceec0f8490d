"""Options and the fixed constants of the continuation."""

from __future__ import annotations

from dataclasses import dataclass


#: Up to this many free nodes the second variation is dense (a null-space basis and ``eigh``).
DENSE_MAX = 800

#: A window of the active set is strongly active when f > STRONG · max f (and above the sign
#: tolerance): the rule of :func:`rodopt.kkt.second_order`.
STRONG = 1e-6

#: A mode is symmetric (antisymmetric) when ``‖φ ∓ Rφ‖ ≤ MIRROR_TOL ‖φ‖`` in the lumped-mass norm,
#: R the reflection x → T − x; the base point must be symmetric to MIRROR_TOL · max(1, max ``|u|``).
MIRROR_TOL = 1e-6

#: Trials of one location (events, folds, bifurcations, the end of the range).
MAX_LOCATE = 40


@dataclass(frozen=True)
class StepControl:
    """The step control of a curve follower: one record for branches in one parameter
    (:attr:`ContinuationOptions.step`) and curves in two (:attr:`rodopt.twoparam.CurveOptions.step`).

    The step starts at `ds`, grows by `grow` after a corrector that converged in at most `fast`
    Newton iterations (up to `ds_max`), halves after a failure or a turn of the tangent sharper than
    `min_cos` (:meth:`turned`), and the follower stops once it falls below `ds_min`
    (:meth:`exhausted`).  The unit of ds is the follower's own (arclength in the lumped-mass norm
    for a branch, the scaled (λ, μ) plane for a curve).
    """

    ds: float
    ds_min: float
    ds_max: float
    grow: float
    fast: int
    min_cos: float

    def after(self, ds: float, iterations: int) -> float:
        """The next step after a point reached in `iterations` Newton iterations with step `ds`."""
        return min(ds * self.grow, self.ds_max) if iterations <= self.fast else ds

    def turned(self, cos: float) -> bool:
        """The tangent turned too sharply (cosine `cos` between the new and the old one): retry halved."""
        return cos < self.min_cos

    def exhausted(self, ds: float) -> bool:
        """The step fell below its floor: the follower stops."""
        return ds < self.ds_min


@dataclass(frozen=True)
class NewtonOptions:
    """The Newton corrector's controls, shared as :class:`StepControl` is: at most `max_iter`
    iterations, converged when the residual is at most `tol` times its scale, difference
    quotients with the relative step `fd_step`."""

    max_iter: int
    tol: float
    fd_step: float

    def converged(self, residual: float, scale: float) -> bool:
        """The residual (∞-norm) is below `tol` relative to max(1, `scale`)."""
        return residual <= self.tol * max(1.0, scale)


class FollowerControls:
    """:attr:`step` and :attr:`newton` of an options record with the flat fields ``ds``, ``ds_min``,
    ``ds_max``, ``grow``, ``fast``, ``min_cos``, ``max_newton``, ``newton_tol`` and ``fd_step``
    (kept flat: the options are written into run keys and journals field by field)."""

    @property
    def step(self) -> StepControl:
        return StepControl(self.ds, self.ds_min, self.ds_max, self.grow, self.fast, self.min_cos)

    @property
    def newton(self) -> NewtonOptions:
        return NewtonOptions(self.max_newton, self.newton_tol, self.fd_step)


@dataclass(frozen=True)
class ContinuationOptions(FollowerControls):
    """Controls of :func:`follow_branch`.

    The step control and the Newton controls are the records the two-parameter curves share
    (:attr:`step`, a :class:`StepControl`; :attr:`newton`, a :class:`NewtonOptions`).

    Parameters
    ----------
    ds, ds_min, ds_max : float
        First, smallest and largest arclength step.  The arclength measures u in the
        lumped-mass (L²) norm, the multipliers and λ as they are.
    grow : float
        Step factor after a corrector that converged in at most `fast` Newton iterations.
    fast : int
    max_newton : int
        Newton iterations per corrector solve.
    max_steps : int
        Accepted steps per direction of a branch.
    max_events : int
        Contact events per direction of a branch (an atom crossing the nodes makes one per node).
    min_cos : float
        A step whose new tangent makes an angle with the old one of cosine below this is
        retried with half the step (keeps the corrector from jumping between branches).
    tol : float
        The certificate's tolerance (as :attr:`rodopt.solve.SolverOptions.tol`).
    newton_tol : float
        Newton stops when the residual is below this, relative to max(1, ``|∇F_h|``).
    locate_tol : float
        Special points are located until the error bound on λ is below this.
    fd_step : float
        Relative step of the central difference in λ.
    n_eigs : int
        Smallest eigenvalues kept per point (all are computed on the dense path).
    eig_tol : float
        An eigenvalue below −eig_tol · max(1, spectral radius) is negative.
    cone_enumerate : int
        Up to this many weakly active windows the cone test enumerates the faces (2^k dense
        eigenproblems); beyond, it is bounded and marked approximate.
    switch_step : float
        The distance ε of a branch switch's first point from the bifurcation point.
    u_max : float or None
        A branch stops when max ``|u|`` exceeds this (default: the model's escape threshold,
        :func:`rodopt.diagnostics.escape_threshold`).
    max_jump : float
        At a contact event no active set resolves, the natural-parameter step (see the module
        docstring) must land on the continuation of the branch.  Where the branch has none (it
        ends there, and the KKT point at λ_e + δ is another one, at a distance that does not
        shrink with δ: the rod in T at 50 per turn, T = 3.0999, energy +4.7e-6), a positive
        value lets the step go on on that point when it is certified, has the Morse index of the
        old one and an energy within max_jump · max(1, ``|F|``) of the predictor's — a jump, as a
        sweep makes it, recorded as such (:attr:`SpecialPoint.passage` ``'jump'``).  0: never.
    """

    ds: float = 0.05
    ds_min: float = 1e-6
    ds_max: float = 0.5
    grow: float = 1.5
    fast: int = 3
    max_newton: int = 12
    max_steps: int = 400
    max_events: int = 200
    min_cos: float = 0.8
    tol: float = 1e-10
    newton_tol: float = 1e-12
    locate_tol: float = 1e-9
    fd_step: float = 1e-6
    n_eigs: int = 6
    eig_tol: float = 1e-10
    cone_enumerate: int = 6
    switch_step: float = 0.05
    u_max: float | None = None
    max_jump: float = 0.0


@dataclass(frozen=True)
class Thresholds:
    """The continuation's fixed thresholds, each with its error model or the reason for its value.

    Relative thresholds multiply the scale named in their line.  They are not options: changing
    one changes which branch points are found, and each is set against the rounding it has to
    sit above or the geometry it stands for.  (The certificate's tolerances are
    :class:`~rodopt.tolerances.Tolerances`, built from :attr:`ContinuationOptions.tol`.)
    """

    #: Mesh coordinates of a window start and its mirror image agree to this × max(1, T): both are
    #: sums of O(T) terms, exact to ~1e-15 T, far below any spacing h.
    mirror_start: float = 1e-9
    #: dx/dT of a node read off two meshes of one cell is 0 or 1 to this: differences of O(h) node
    #: positions over h/4, exact to ~1e-15 / h.
    node_rate: float = 1e-6
    #: A node is k h (T − j h) when within this × h: positions are exact to ~1e-15 T.
    node_label: float = 1e-7
    #: A Newton residual this many times its best so far is divergence (quadratic convergence
    #: never grows it; a wrong active set or a model that refuses λ does).
    newton_divergence: float = 1e8
    #: Below this in T's residual the TContinuer may test the rounding floor: far above every
    #: floor measured (≤ 1e-10 up to 600 nodes per unit length at the cell edges).
    floor_test: float = 1e-6
    #: A rate along the unit tangent below this × max(1, ``|t|``) is zero: the tangent solve's
    #: rounding (condition ≲ 1e6 times eps).
    rate_zero: float = 1e-9
    #: The location stops when the bracket in σ is below this × max(1, ds): the rounding of s.
    bracket_floor: float = 1e-14
    #: The Illinois point is kept this fraction of the bracket from its ends (a secant step onto an
    #: end brings nothing).
    secant_margin: float = 1e-3
    #: dT/ds is taken at least this in divisions (a tangent exactly along u).
    slope_floor: float = 1e-12
    #: A start's multipliers between 0 and this × max f are an interior point's tail: polished first.
    multiplier_tail: float = 1e-6
    #: Windows whose crossing, interpolated from the located point towards the step's end, lies within
    #: this fraction of the way cross with it (mirror images, interiors of an interval).
    cross_together: float = 1e-6
    #: A natural-parameter step δ below this × max(1, ``|λ|``) is no step (λ's rounding).
    natural_min: float = 1e-12
    #: A natural-parameter point within this (relative, L²) of its predictor is on it: the
    #: corrector's rounding, far below any step's curvature term.
    on_predictor: float = 1e-7
    #: A natural-parameter point lies within this fraction of the step from its predictor (the
    #: predictor's error is second order in the step).
    natural_distance: float = 0.5
    #: Its energy matches the predictor's to this fraction of the predicted change ...
    natural_energy: float = 0.25
    #: ... plus this × max(1, ``|F|``) (the energy's rounding and the corrector's tolerance).
    energy_slack: float = 1e-9
    #: An event within this × ds of the previous point is at once (a window crossing back).
    at_once: float = 1e-6
    #: An inactive window with ``|B|`` ≤ this × tol × max(1, max ``|u|``) is at zero for the fork scan:
    #: B's rounding at an event is ~tol · max ``|u|``; a hundredfold keeps the windows about to close.
    fork_zero: float = 1e2
    #: At most this many such windows are tried for a fork (each a corrector and a tangent solve).
    fork_windows: int = 8
    #: An eigenvector is on one side of every weak window when their values are of one sign to this
    #: (unit lumped-mass norm: rounding of the eigensolver).
    cone_sign: float = 1e-9
    #: A mesh is mirror symmetric when x + x reversed = T to this × max(1, T).
    mirror_mesh: float = 1e-12
    #: Two special points are one when λ and u agree to this (relative): a location's error bound
    #: is locate_tol = 1e-9, a different point differs at O(1).
    same_point: float = 1e-6
    #: A fold or bifurcation whose location stopped with an error bound above this × locate_tol × max(1,
    #: ``|λ|``) was not located (the corrector failed inside the bracket): the step is retried smaller.
    unlocated: float = 1e3
    #: a(u) and b(u) are sampled at this many u on a point's range of u to tell a valid model: a model
    #: that is not valid there changes within the range (a sign of a, a pole of b), not between samples
    #: at the scale of a step.
    model_samples: int = 201
    #: Bisections in λ for where the model stops being valid (from a range of O(1) to ~1e-12 of it).
    model_bisections: int = 40
    #: A branch escapes where a(u) or b(u) has grown by this factor over its values within 1 of the end
    #: values (:func:`~rodopt.continuation.families.growth_bound`): twelve digits of the model's scale,
    #: beyond which F_h and its derivatives are that model's rounding.
    escape_growth: float = 1e12
    #: The growth bound is only asked for past this distance in max ``|u|`` from the end values (a
    #: bound nearer than that would be a scale of the model, not an escape).
    escape_floor: float = 10.0
    #: A T this × CELL_EDGE·h from a cell boundary is at it (a frozen mesh); corrector points closer
    #: are refused (the rounding floor quadruples there, :data:`CELL_EDGE`).
    boundary_zone: float = 0.25
    #: Near a fold (``|dT/ds|`` below this in the unit tangent) the crossing of a cell boundary keeps the
    #: arclength row; above it T is held at the landing.
    crossing_slope: float = 0.25
    #: A step with T fixed at the edge of a cell is refused when its point lies farther than this
    #: fraction of the step from the predictor (it skipped what the branch does in between).
    edge_distance: float = 0.5

    # ---- the two-parameter curves (rodopt.twoparam) ----

    #: The equivariance of G under a candidate symmetry S is tested at random points this fraction
    #: of max(1, max ``|y|``) (per block: u, multipliers) around the S-even point: far enough that a
    #: system symmetric only at the point fails, near enough to stay where the model is valid.
    symmetry_spread: float = 0.1
    #: ... and again at μ + this × max(1, ``|μ|``): a symmetry of G at one μ only is none of the family.
    symmetry_mu_offset: float = 1e-3
    #: G(S z) = S G(z) to this × max(1, ``|G(z)|``): G's evaluation rounds to ~1e-15 of its terms
    #: (times the condition of the cell sums), so a symmetric system passes by orders and a broken
    #: symmetry of any size above rounding fails.
    equivariance: float = 1e-9
    #: D³F_h[φ] is a central difference of Hessians with step this × ``fd_step`` (relative): truncation
    #: O(ε²) against rounding O(eps/ε) is smallest at ε ~ eps^(1/3) ≈ 6e-6, near 10 × fd_step = 1e-5.
    third_derivative_step: float = 10.0
    #: A curve point's Newton stops as soon as its stated error (the next λ-correction at fixed μ) is
    #: below this fraction of ``locate_tol``; at the last iteration the error need only meet the bound.
    #: Newton converges quadratically near the curve: the next iteration would cost a solve to shrink
    #: an error already a hundredth of the bound.
    curve_early_stop: float = 0.01
    #: A branch reached the end of its λ window when its last point is within max(this × ``locate_tol``,
    #: ``window_end_rounding`` × max(1, ``|λ|``)) of it: the location's error bound and λ's rounding.
    window_end: float = 10.0
    #: ... the second term: λ's rounding, relative.
    window_end_rounding: float = 1e-12
    #: A re-location window that held no point is widened by this factor, up to this fraction of the
    #: λ range (the window stays local to the predicted λ*).
    window_growth: float = 1.5
    #: ... the cap, as a fraction of the λ range.
    window_cap: float = 0.25


#: The thresholds in use.
THRESHOLDS = Thresholds()
