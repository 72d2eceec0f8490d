"""Special points traced in the (μ, λ) plane: the options and records, the symmetries, the extended
systems, Newton and the pseudo-arclength curve, the first location along λ, the driver, the
re-location per μ."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
import scipy.sparse as sp

from ..continuation import ContinuationOptions, follow_branch
from ..continuation.families import lu_solve
from ..continuation.options import THRESHOLDS as TH
from ..continuation.options import FollowerControls
from ..models import ModelError
from ..solve import SolverOptions
from ..transcribe import Problem
from ..curve import EventCurve
from .plane import Plane, contact_structure, kkt_point, strong_weak, structure_label

#: The kinds of special point :func:`trace_special_point` follows.
KINDS = ("fold", "bifurcation", "event")

#: Named contact events (``kind='event', event=NAME``, or ``kind=NAME`` for short).
EVENT_NAMES = ("onset", "interval", "p-change")

#: A point counts as S-even when its S-odd part, less its component along the critical mode, is
#: below SYMMETRY_TOL · max(1, ``‖y‖``) (∞-norms).
SYMMETRY_TOL = 1e-7

#: A critical mode counts as S-odd when its S-even part is below MODE_TOL of it (∞-norms).
MODE_TOL = 1e-3


@dataclass(frozen=True)
class CurveOptions(FollowerControls):
    """Controls of :func:`trace_special_point`.

    The step control and the Newton controls are the records a one-parameter continuation has
    (:attr:`step`, a :class:`~rodopt.continuation.options.StepControl`; :attr:`newton`, a
    :class:`~rodopt.continuation.options.NewtonOptions`), with the defaults of a curve.

    Parameters
    ----------
    ds, ds_min, ds_max : float
        First, smallest and largest step in the (λ, μ) plane, measured in units of the two
        ranges: Δs² = (Δλ/Λ)² + (Δμ/M)² with Λ, M the widths of `lam_range`, `mu_range`.
    grow : float
        Step factor after a corrector that converged in at most `fast` Newton iterations.
    fast : int
    max_newton : int
        Newton iterations per corrector.
    max_points : int
        Curve points per direction.
    min_cos : float
        A step whose new tangent (in the scaled plane) turns by an angle of cosine below this
        is retried with half the step.
    newton_tol : float
        Newton stops when every block of the residual is below this, relative to the size of
        its terms.
    locate_tol : float
        The bound each point's stated error must meet (the tolerance of the output).
    structure_tol : float
        Bracket width in λ to which a change of contact structure is bisected.
    fd_step : float
        Relative step of the differences in λ, μ (forward) and of D³F_h[φ] (central).
    relocate_window : float
        Re-location: the first half-width of the λ window around the predicted λ*, as a
        fraction of Λ (at least four times the last change of λ).
    """

    ds: float = 0.05
    ds_min: float = 1e-5
    ds_max: float = 0.1
    grow: float = 1.5
    fast: int = 3
    max_newton: int = 15
    max_points: int = 200
    min_cos: float = 0.9
    newton_tol: float = 1e-11
    locate_tol: float = 1e-9
    structure_tol: float = 1e-6
    fd_step: float = 1e-6
    relocate_window: float = 0.02


def _signed_permutation(plane: Plane, A: np.ndarray, which: str):
    """(perm, sign) of S on y = (v, f_A): ``(S y)_i = sign_i y_perm(i)``; None if S does not map A onto A."""
    fam = plane.fam
    n, m = fam.n, len(A)
    perm = np.arange(n + m)
    sign = np.ones(n + m)
    if "mirror" in which:
        if not fam.mesh.is_symmetric():
            return None
        perm[:n] = np.arange(n)[::-1]
        pos = {int(w): k for k, w in enumerate(A)}
        for k, w in enumerate(A):
            img = int(fam.mirror[w])
            if img < 0 or img not in pos:
                return None
            perm[n + k] = n + pos[img]
    if "sign" in which:
        sign[:] = -1.0
    return perm, sign


def _apply(S, y):
    perm, sign = S
    return sign * y[perm]


def _fixed_bases(S, size: int) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Orthonormal bases (columns) of Fix(S) and Fix(−S) for a signed permutation S with S² = I."""
    perm, sign = S
    even, odd = [], []
    seen = np.zeros(size, bool)
    r2 = 1 / math.sqrt(2)
    for i in range(size):
        if seen[i]:
            continue
        j = int(perm[i])
        seen[i] = seen[j] = True
        if j == i:
            (even if sign[i] > 0 else odd).append(([i], [1.0]))
        else:
            even.append(([i, j], [r2, sign[i] * r2]))
            odd.append(([i, j], [r2, -sign[i] * r2]))

    def basis(cols):
        rows = [r for c in cols for r in c[0]]
        vals = [v for c in cols for v in c[1]]
        idx = [k for k, c in enumerate(cols) for _ in c[0]]
        return sp.csr_matrix((vals, (rows, idx)), shape=(size, len(cols)))
    return basis(even), basis(odd)


def _find_symmetry(plane: Plane, y, phi, lam, mu, A):
    """The symmetry S the mode φ breaks at the point y: G S-equivariant, y S-even, φ S-odd.

    A located pitchfork is ill-conditioned along its mode: the corrector's point may have drifted
    along φ by about √tol, so y counts as S-even when its S-odd part is along φ (to
    SYMMETRY_TOL), and φ as S-odd when its S-even part is below MODE_TOL of it.  Returns
    (name, S, the S-even projection of y) or None.
    """
    rng = np.random.default_rng(7)
    n = plane.fam.n
    scale = max(1.0, float(np.abs(y).max()))
    spread = np.concatenate([np.full(n, TH.symmetry_spread * max(1.0, float(np.abs(y[:n]).max()) if n else 1.0)),
                             np.full(y.size - n, TH.symmetry_spread * max(1.0, float(np.abs(y[n:]).max())
                                                                           if y.size > n else 1.0))])
    for which in ("mirror", "sign", "mirror+sign"):
        S = _signed_permutation(plane, A, which)
        if S is None:
            continue
        odd = 0.5 * (y - _apply(S, y))
        off = odd - (odd @ phi) / (phi @ phi) * phi
        if np.abs(off).max() > SYMMETRY_TOL * scale:
            continue
        if np.abs(phi + _apply(S, phi)).max() > MODE_TOL * float(np.abs(phi).max()):
            continue
        even = y - odd
        ok = True
        for dmu in (0.0, TH.symmetry_mu_offset * max(1.0, abs(mu))):
            for _ in range(2):
                z = even + spread * rng.standard_normal(y.size)
                try:
                    r1 = plane.eval(z, lam, mu + dmu, A)[0]
                    r2 = plane.eval(_apply(S, z), lam, mu + dmu, A)[0]
                except (ModelError, RuntimeError, FloatingPointError):
                    ok = False
                    break
                if not (np.all(np.isfinite(r1)) and
                        np.abs(r2 - _apply(S, r1)).max() <= TH.equivariance * max(1.0, float(np.abs(r1).max()))):
                    ok = False
                    break
            if not ok:
                break
        if ok:
            return which, S, even
    return None


# ---- the extended systems ---------------------------------------------------------------

class _Critical:
    """G = 0, K φ = 0, ⟨ℓ, φ⟩ = 1 with y = Q_s c ∈ Fix(S), φ = Q_a d ∈ Fix(−S) (Q = I for a fold).

    X = [c, d, λ, μ]."""

    window = -1

    def set_window(self, j: int):
        """(No event window: folds and bifurcations.)"""

    def __init__(self, plane: Plane, A, Qs, Qa, ell):
        self.p, self.A = plane, np.asarray(A, int)
        self.Qs, self.Qa = Qs.tocsr(), Qa.tocsr()
        self.QsT, self.QaT = self.Qs.T.tocsr(), self.Qa.T.tocsr()
        self.ns, self.na = Qs.shape[1], Qa.shape[1]
        self.ell = np.asarray(ell, float)            # in d-coordinates
        self.size = self.ns + self.na + 2

    def pack(self, y, phi, lam, mu) -> np.ndarray:
        return np.concatenate([self.QsT @ y, self.QaT @ phi, [lam, mu]])

    def parts(self, X):
        return self.Qs @ X[:self.ns], self.Qa @ X[self.ns:self.ns + self.na], float(X[-2]), float(X[-1])

    def system(self, X):
        p, A = self.p, self.A
        fam = p.fam
        n = fam.n
        y, phi, lam, mu = self.parts(X)
        r, e, g, H, u = p.eval(y, lam, mu, A)
        K = fam.jacobian(H, A)
        Kphi = K @ phi
        dl, dm = p.steps(lam, mu)
        cols_G, cols_K = [], []
        for (a, step) in (((lam + dl, mu), dl), ((lam, mu + dm), dm)):     # forward differences
            rp, _, _, Hp, _ = p.eval(y, *a, A)
            cols_G.append((rp - r) / step)
            cols_K.append((fam.jacobian(Hp, A) @ phi - Kphi) / step)
        # D(Kφ)/Dy = [[D³F_h[φ_v], 0], [0, 0]]: the Hessian's directional derivative along φ_v
        pv = phi[:n]
        eps = p.copt.fd_step * TH.third_derivative_step * max(1.0, float(np.abs(u).max())) / max(float(np.abs(pv).max()), 1e-300)
        shift = np.concatenate([pv, np.zeros(len(A))])
        Hp = p.eval(y + eps * shift, lam, mu, A)[3]
        Hm = p.eval(y - eps * shift, lam, mu, A)[3]
        T = ((Hp - Hm)[1:-1, 1:-1] / (2 * eps)).tocsr()
        T = sp.bmat([[T, None], [None, sp.csr_matrix((len(A), len(A)))]], format="csr") if len(A) else T
        R = np.concatenate([self.QsT @ r, self.QaT @ Kphi, [self.ell @ X[self.ns:self.ns + self.na] - 1.0]])
        J = sp.bmat([
            [self.QsT @ K @ self.Qs, sp.csr_matrix((self.ns, self.na)),
             sp.csr_matrix((self.QsT @ cols_G[0])[:, None]), sp.csr_matrix((self.QsT @ cols_G[1])[:, None])],
            [self.QaT @ T @ self.Qs, self.QaT @ K @ self.Qa,
             sp.csr_matrix((self.QaT @ cols_K[0])[:, None]), sp.csr_matrix((self.QaT @ cols_K[1])[:, None])],
            [sp.csr_matrix((1, self.ns)), sp.csr_matrix(self.ell[None, :]), sp.csr_matrix((1, 1)),
             sp.csr_matrix((1, 1))]], format="csc")
        gscale = max(1.0, float(np.abs(g).max()))
        kscale = max(1.0, float(abs(H).max()) * max(float(np.abs(phi).max()), 1.0))
        blocks = [(R[:self.ns], gscale), (R[self.ns:self.ns + self.na], kscale), (R[-1:], 1.0)]
        return R, J, blocks, (e, u, y)

    def state(self, X, info):
        """(u, full multipliers, energy) of the point."""
        e, u, y = info
        f = np.zeros(self.p.fam.M)
        f[self.A] = y[self.p.fam.n:]
        return u, f, e


class _Crossing:
    """G = 0 on A and the crossing of window j: B_j(u) = 0 (j ∉ A) or f_j = 0 (j ∈ A).  X = [y, λ, μ]."""

    def __init__(self, plane: Plane, A, j: int):
        self.p, self.A = plane, np.asarray(A, int)
        self.set_window(j)

    def set_window(self, j: int):
        self.window = int(j)
        pos = np.flatnonzero(self.A == j)
        self.slot = int(pos[0]) if pos.size else -1           # j ∈ A: its multiplier's position
        self.size = self.p.fam.n + len(self.A) + 2

    def pack(self, y, lam, mu) -> np.ndarray:
        return np.concatenate([y, [lam, mu]])

    def event_value(self, y, lam, mu):
        fam = self.p.fam
        if self.slot >= 0:
            return float(y[fam.n + self.slot])
        return float((fam.W[self.window] @ self.p.full_u(y[:fam.n], lam, mu))[0])

    def system(self, X):
        p, A = self.p, self.A
        fam = p.fam
        n, m = fam.n, len(A)
        y, lam, mu = X[:-2], float(X[-2]), float(X[-1])
        r, e, g, H, u = p.eval(y, lam, mu, A)
        K = fam.jacobian(H, A)
        dl, dm = p.steps(lam, mu)
        cols, ecol = [], []
        E = self.event_value(y, lam, mu)
        for (a, step) in (((lam + dl, mu), dl), ((lam, mu + dm), dm)):         # forward differences
            cols.append((p.eval(y, *a, A)[0] - r) / step)
            ecol.append((self.event_value(y, *a) - E) / step)
        Ey = np.zeros(n + m)
        if self.slot >= 0:
            Ey[n + self.slot] = 1.0
        else:
            Ey[:n] = fam.Wf[self.window].toarray().ravel()
        R = np.concatenate([r, [E]])
        J = sp.bmat([[K, sp.csr_matrix(cols[0][:, None]), sp.csr_matrix(cols[1][:, None])],
                     [sp.csr_matrix(Ey[None, :]), sp.csr_matrix([[ecol[0]]]), sp.csr_matrix([[ecol[1]]])]],
                    format="csc")
        gscale = max(1.0, float(np.abs(g).max()))
        return R, J, [(R[:n + m], gscale), (R[-1:], max(1.0, float(np.abs(u).max())))], (e, u, y)

    def state(self, X, info):
        e, u, y = info
        f = np.zeros(self.p.fam.M)
        f[self.A] = y[self.p.fam.n:]
        return u, f, e


# ---- Newton and the curve -------------------------------------------------------------

@dataclass
class _Node:
    X: np.ndarray
    u: np.ndarray
    f: np.ndarray
    energy: float
    error: float
    its: int
    window: int
    t: np.ndarray | None = None
    J: object = None                # the Jacobian of the system at X (for the tangent)


def _row(sys_, kind: str, X0=None, t=None, ds=0.0, value=0.0, spans=(1.0, 1.0)):
    """The closing row: ('arc', X0, t, ds), ('mu', value) or ('lam', value) as (vector, residual function)."""
    r = np.zeros(sys_.size)
    if kind == "arc":
        L, M = spans
        r[-2], r[-1] = t[-2] / L ** 2, t[-1] / M ** 2
        return r, (lambda X: float(r @ (X - X0)) - ds)
    r[-1 if kind == "mu" else -2] = 1.0
    return r, (lambda X: float(X[-1 if kind == "mu" else -2]) - value)


def _newton(sys_, X, row, opts: CurveOptions):
    """Newton on [system; row] from X: a _Node (error: the next λ-correction at fixed μ) or None."""
    rvec, rfun = row
    rowm = sp.csr_matrix(rvec[None, :])
    emu = np.zeros(sys_.size)
    emu[-1] = 1.0
    emu = sp.csr_matrix(emu[None, :])
    X = X.copy()
    for it in range(opts.newton.max_iter + 1):
        try:
            R, J, blocks, info = sys_.system(X)
        except (ModelError, RuntimeError, FloatingPointError):
            return None
        if not np.all(np.isfinite(R)):
            return None
        rr = rfun(X)
        small = all(float(np.abs(b).max()) <= opts.newton_tol * s for b, s in blocks if b.size) and \
            abs(rr) <= opts.newton_tol * max(1.0, float(np.abs(X[-2:]).max()))
        if small:
            # the next correction with μ held: its λ-component is the stated error
            d = lu_solve(sp.vstack([J, emu]).tocsc(), -np.concatenate([R, [0.0]]))
            if d is None:
                return None
            err = abs(float(d[-2]))
            if err <= TH.curve_early_stop * opts.locate_tol or (err <= opts.locate_tol and it == opts.newton.max_iter):
                u, f, e = sys_.state(X, info)
                return _Node(X, u, f, e, err, it, sys_.window, J=J)
        if it == opts.newton.max_iter:
            return None
        d = lu_solve(sp.vstack([J, rowm]).tocsc(), -np.concatenate([R, [rr]]))
        if d is None or not np.all(np.isfinite(d)):
            return None
        X = X + d
    return None


def _tangent(sys_, node: _Node, t_prev, spans):
    """The unit tangent of the curve at the node (scaled plane norm of its (λ, μ) part 1), ⟨t_prev, t⟩ > 0."""
    J = node.J if node.J is not None and node.window == sys_.window else sys_.system(node.X)[1]
    rhs = np.zeros(sys_.size)
    rhs[-1] = 1.0
    t = lu_solve(sp.vstack([J, sp.csr_matrix(t_prev[None, :])]).tocsc(), rhs)
    if t is None:
        return None
    L, M = spans
    norm = math.hypot(t[-2] / L, t[-1] / M)
    return t / norm if norm > 0 else None


def _plane_cos(a, b, spans) -> float:
    L, M = spans
    va, vb = np.array([a[-2] / L, a[-1] / M]), np.array([b[-2] / L, b[-1] / M])
    return float(va @ vb / (np.linalg.norm(va) * np.linalg.norm(vb)))


def _accept(sys_, node: _Node, onset: bool, opts=None, row=None):
    """Check node as a KKT point of the whole problem; for the onset switch to a window that closed.

    Returns (node or None, reason)."""
    p = sys_.p
    for _ in range(8):
        drop, enter = p.violations(node.u, node.f, sys_.A, skip=(sys_.window,) if sys_.window >= 0 else ())
        if not drop.size and not enter.size:
            return node, ""
        if not onset or drop.size or not enter.size:
            return None, "the active set changes"
        B = p.fam.W @ node.u
        j = int(enter[np.argmin(B[enter])])
        sys_.set_window(j)
        again = _newton(sys_, node.X, row, opts)
        if again is None:
            return None, f"the onset moves to window {j} and the corrector fails there"
        node = again
    return None, "the onset window keeps changing"


def _follow_curve(sys_, start: _Node, sign: int, lam_range, mu_range, opts: CurveOptions, spans, onset):
    """Follow from start towards sign·μ; (nodes after start, reason)."""
    e_mu = np.zeros(sys_.size)
    e_mu[-1] = float(sign)
    t = _tangent(sys_, start, e_mu, spans)
    if t is None:
        return [], "the extended system is singular at the start"
    if t[-1] * sign < 0:
        t = -t
    cur = replace(start, t=t)
    out: list = []
    ds = opts.ds
    window0 = sys_.window
    reason = f"{opts.max_points} points"
    why = "the corrector failed"
    while len(out) < opts.max_points:
        if opts.step.exhausted(ds):
            reason = f"the step fell below ds_min = {opts.ds_min:g} at μ = {cur.X[-1]:.10g} ({why})"
            break
        why = "the corrector failed"
        sys_.set_window(cur.window)
        row = _row(sys_, "arc", cur.X, cur.t, ds, spans=spans)
        node = _newton(sys_, cur.X + ds * cur.t, row, opts)
        if node is None:
            ds *= 0.5
            continue
        mu, lam = float(node.X[-1]), float(node.X[-2])
        end = None
        if mu > mu_range[1] or mu < mu_range[0]:
            end = ("mu", mu_range[1] if mu > mu_range[1] else mu_range[0])
        elif lam > lam_range[1] or lam < lam_range[0]:
            end = ("lam", lam_range[1] if lam > lam_range[1] else lam_range[0])
        if end is not None:
            k = -1 if end[0] == "mu" else -2
            frac = (end[1] - cur.X[k]) / (node.X[k] - cur.X[k]) if node.X[k] != cur.X[k] else 0.0
            row = _row(sys_, end[0], value=end[1])
            last = _newton(sys_, cur.X + frac * (node.X - cur.X), row, opts)
            if last is None:
                ds *= 0.5
                continue
            last, why = _accept(sys_, last, onset, opts=opts, row=row)
            if last is None:
                ds *= 0.5
                continue
            out.append(last)
            reason = f"reached {'μ' if end[0] == 'mu' else 'λ'} = {end[1]:g}"
            break
        node, why = _accept(sys_, node, onset, opts=opts, row=row)
        if node is None:
            if ds <= 4 * opts.ds_min:
                reason = f"{why} at μ ≈ {cur.X[-1]:.8g}, λ ≈ {cur.X[-2]:.8g}"
                break
            ds *= 0.5
            continue
        t = _tangent(sys_, node, cur.t, spans)
        if t is None or opts.step.turned(_plane_cos(t, cur.t, spans)):
            why = "the tangent turned"
            ds *= 0.5
            continue
        node.t = t
        out.append(node)
        cur = node
        ds = opts.step.after(ds, node.its)
    sys_.set_window(window0)
    return out, reason


# ---- the first location along λ ---------------------------------------------------------

def _normalize_kind(kind: str, event) -> tuple[str, object]:
    if kind in EVENT_NAMES:
        return "event", kind
    if kind not in KINDS:
        raise ValueError(f"trace_special_point: kind {kind!r}; expected one of {KINDS + EVENT_NAMES}")
    if kind == "event":
        event = "onset" if event is None else event
        if not (event in EVENT_NAMES or (isinstance(event, (int, np.integer)) and not isinstance(event, bool)
                                         and event >= 0)):
            raise ValueError(f"trace_special_point: event {event!r}; expected one of {EVENT_NAMES} or an index ≥ 0")
    return kind, event


def _is_onset(br, sp_) -> bool:
    p = br.points[sp_.point]
    changed = np.zeros_like(p.active)
    changed[list(sp_.windows)] = True
    after = p.active
    before = (after & ~changed) | (changed & ~after)
    return bool((not before.any() and after.any()) or (before.any() and not after.any()))


def _structure_change(name: str, a: tuple, b: tuple) -> bool:
    if name == "interval":
        return {a[0], b[0]} == {"point", "interval"}
    return a[0] == b[0] == "interval" and a[1] != b[1]


#: The first location follows the branch in windows of this fraction of the λ range (growing by
#: half each time up to a quarter), so that it stops soon after the special point instead of
#: following every contact event to the end of the range.
SEARCH_CHUNK = 1 / 16


def _search(plane: Plane, kind, event, lam0, lam_range, mu0, start, direction, copt, solver):
    """Follow the branch from λ₀ at μ₀ in windows of λ until the special point is met.

    Returns (found, why): found is (branch, special point, the direction in λ it is approached
    from, the branch point before it) — for a change of contact structure the two branch points
    on its sides as ((λa, label, state), (λb, label, state)) — or None, with why the search
    stopped.
    """
    lam_lo, lam_hi = lam_range
    width = SEARCH_CHUNK * (lam_hi - lam_lo)
    want = "event" if kind == "event" else kind
    d, lam, seed = direction, float(lam0), start
    seen_events = 0
    prev = None
    for _ in range(200):
        far = min(lam_hi, lam + width) if d > 0 else max(lam_lo, lam - width)
        if far == lam:
            return None, f"the branch reaches the end of the range at λ = {lam:g}"
        lo, hi = min(lam, far), max(lam, far)
        res = follow_branch(lambda x: plane.problem(x, mu0), lam, lo, hi, seed, options=copt, direction=d,
                            solver=solver)
        br = res.branches[0]
        pts = br.points if d > 0 else br.points[::-1]
        specials = sorted((s for s in res.special_points if s.branch == 0), key=lambda s: abs(s.s))
        if kind == "event" and event in ("interval", "p-change"):
            for q in pts:
                lab = contact_structure(plane.problem(q.param, mu0), q.u, q.force, plane.copt.tol)
                cur = (q.param, lab, (q.u, q.force, q.energy))
                if prev is not None and _structure_change(event, prev[1], lab):
                    return (prev, cur), ""
                prev = cur
        else:
            for s in specials:
                if s.type != want:
                    continue
                if kind == "event" and event == "onset" and not _is_onset(br, s):
                    continue
                if kind == "event" and not isinstance(event, str):
                    if seen_events < int(event):
                        seen_events += 1
                        continue
                # the direction in λ the branch approaches the point from, and the point before it
                at = next(i for i, q in enumerate(pts) if q is br.points[s.point])
                before = pts[at - 1] if at > 0 else pts[at]
                approach = int(np.sign(s.param - before.param)) or d
                return (br, s, approach, before), ""
        last = pts[-1]
        reason = br.ends[1] if d > 0 else br.ends[0]
        scale = max(TH.window_end * copt.locate_tol, TH.window_end_rounding * max(1.0, abs(far)))
        if abs(last.param - far) <= scale:
            lam = far
        elif abs(last.param - lam) <= scale and len(pts) > 1:
            d = -d                    # the branch turned back at a fold inside the window
            lam = last.param
        else:
            return None, f"the branch ends: {reason}"
        seed = last
        width = min(TH.window_growth * width, TH.window_cap * (lam_hi - lam_lo))
    return None, "200 windows of λ"


# ---- the driver -------------------------------------------------------------------------

def trace_special_point(problem_at2: Callable[[float, float], Problem], kind: str, lam_range, mu_range,
                        lam0: float | None = None, mu0: float | None = None, *, event=None, start=None,
                        direction: int = +1, key: str = "lam", key2: str = "mu", method: str = "auto",
                        options: CurveOptions | None = None, continuation: ContinuationOptions | None = None,
                        solver: SolverOptions | None = None) -> EventCurve:
    """Locate a special point along λ at μ₀, then follow it as μ runs over `mu_range`.

    Parameters
    ----------
    problem_at2 : callable
        (λ, μ) ↦ :class:`~rodopt.transcribe.Problem`, on one fixed mesh.
    kind : str
        ``'fold'``, ``'bifurcation'``, ``'event'``, or an event's name (``'onset'``,
        ``'interval'``, ``'p-change'``) for ``kind='event'`` with that `event`.
    lam_range, mu_range : (float, float)
        The box of the (λ, μ) plane: the first location runs over `lam_range` at μ₀, the curve
        stops where it leaves the box (its last point on the boundary).
    lam0 : float, optional
        Where the search along λ starts (default: the end of `lam_range` it runs away from).
    mu0 : float, optional
        The μ of the first location (default ``mu_range[0]``); the curve is followed from
        there both ways within `mu_range`.
    event : str or int, optional
        For ``kind='event'``: ``'onset'`` (default), ``'interval'``, ``'p-change'``, or the
        index (from 0) of the contact event met along λ from λ₀.
    start : Solution, ndarray or None
        The point at (λ₀, μ₀) to start from (:func:`~rodopt.continuation.follow_branch`).
    direction : int
        +1: search towards increasing λ from λ₀, −1 decreasing.  The first special point of
        the kind met is the one followed.
    key, key2 : str
        The names of λ and μ in :meth:`EventCurve.table`.
    method : {'auto', 'extended', 'relocate'}
        ``'auto'``: the extended system where it applies (folds, window events, bifurcations
        breaking a symmetry), re-location otherwise.
    options : CurveOptions, optional
    continuation : ContinuationOptions, optional
        For the location along λ (and the re-location's branches).
    solver : SolverOptions, optional
        IPOPT's options for a start from None.

    Returns
    -------
    EventCurve

    Raises
    ------
    ValueError
        For an unknown kind, empty ranges, or a λ₀ or μ₀ outside them.
    RuntimeError
        If no special point of the kind is found along λ at μ₀, or the extended system does
        not converge at the located point.

    Notes
    -----
    The search along λ follows the branch in windows of λ (:data:`SEARCH_CHUNK` of the range,
    growing) and stops at the window holding the first special point of the kind, so that it
    does not walk every later contact event to the end of the range.

    Every new :class:`~rodopt.models.Model` costs a CasADi build (about a millisecond at tens
    of cells): a `problem_at2` whose λ only moves the end values should reuse one Model per μ
    (for instance through :func:`functools.lru_cache`).

    For ``rodopt continue CONFIG --event NAME --param KEY --param2 KEY2 --from2 A --to2 B``:
    ``problem_at2(λ, μ)`` is the config with KEY = λ and KEY2 = μ, `kind` is NAME, `mu_range`
    is (A, B), `lam0` and `mu0` the config's values, `key`, `key2` are KEY and KEY2, and
    :meth:`EventCurve.table` gives ``curve.csv``'s columns.

    Examples
    --------
    The Bratu fold of −u'' = λ e^{μu} (u = 0 at the ends) lies at λ*(1)/μ (v = μu scales μ
    out); its curve over μ ∈ [0.5, 2]:

    >>> from rodopt import Problem, make_mesh, make_model
    >>> mesh = make_mesh(1.0, 20, window=0.5)
    >>> at2 = lambda lam, mu: Problem(make_model("custom", {"lam": lam, "mu": mu}, a="1",
    ...                                          b="-2*lam*exp(mu*u)/mu"), mesh, 0.0, 0.0)
    >>> curve = trace_special_point(at2, "fold", (0.5, 8.0), (0.5, 2.0), lam0=0.5, mu0=1.0,
    ...                             start=np.zeros(mesh.n))
    >>> bool(np.allclose(curve.lam * curve.mu, curve.lam[curve.start], rtol=1e-8))
    True
    """
    t_start = time.perf_counter()
    opts = options or CurveOptions()
    copt = continuation or ContinuationOptions(locate_tol=opts.locate_tol)
    kind, event = _normalize_kind(kind, event)
    lam_lo, lam_hi = map(float, lam_range)
    mu_lo, mu_hi = map(float, mu_range)
    if not (lam_lo < lam_hi and mu_lo < mu_hi):
        raise ValueError(f"trace_special_point: empty range λ ∈ {lam_range!r} or μ ∈ {mu_range!r}")
    if method not in ("auto", "extended", "relocate"):
        raise ValueError(f"trace_special_point: method {method!r}; expected 'auto', 'extended' or 'relocate'")
    direction = 1 if direction >= 0 else -1
    lam0 = (lam_lo if direction > 0 else lam_hi) if lam0 is None else float(lam0)
    mu0 = mu_lo if mu0 is None else float(mu0)
    if not (lam_lo <= lam0 <= lam_hi and mu_lo <= mu0 <= mu_hi):
        raise ValueError(f"trace_special_point: (λ₀, μ₀) = ({lam0!r}, {mu0!r}) is outside the ranges")
    plane = Plane(problem_at2, lam0, mu0, copt)
    spans = (lam_hi - lam_lo, mu_hi - mu_lo)
    structure = kind == "event" and event in ("interval", "p-change")
    found, why = _search(plane, kind, event, lam0, (lam_lo, lam_hi), mu0, start, direction, copt, solver)
    name = event if kind == "event" and isinstance(event, str) else kind
    if found is None:
        what = f"event {event}" if kind == "event" and not isinstance(event, str) else name
        raise RuntimeError(f"trace_special_point: no {what} along λ ∈ [{lam_lo:g}, {lam_hi:g}] from λ₀ = {lam0:g} "
                           f"at μ₀ = {mu0:g} ({why})")
    if structure:
        return _trace_structure(plane, found, event, lam_range, mu_range, mu0, key, key2, opts, t_start)
    if name not in ("onset",) and kind == "event":
        name = "event"
    br, sp0, direction, before = found
    point = br.points[sp0.point]
    detail = f"{sp0.type} at λ = {sp0.param:.10g} (μ₀ = {mu0:g}): {sp0.detail}"
    if kind == "event":
        windows = list(sp0.windows)
        if name == "onset":
            # on the side without contact: no window closed, the event is B_j = 0 for the window
            # of the event with the least B (mirror images cross together)
            A = np.zeros(0, int)
            j = int(min(windows, key=lambda w: point.B[w]))
        else:
            A = np.flatnonzero(point.active)
            j = int(windows[0])
        sys_ = _Crossing(plane, A, j)
        y0 = np.concatenate([point.u[1:-1], point.force[A]])
        X0 = sys_.pack(y0, sp0.param, mu0)
        ext = True
    else:
        if kind == "fold":
            A = np.flatnonzero(point.active)
        else:
            strong, weak = strong_weak(plane, point.u, point.force, point.active)
            A = strong if sp0.space == "P" else np.union1d(strong, weak).astype(int)
        y0 = np.concatenate([point.u[1:-1], point.force[A]])
        phi, ell = _null_vector(plane, y0, sp0, A, mu0)
        size = y0.size
        ident = sp.identity(size, format="csr")
        Qs, Qa = ident, ident
        ext = method != "relocate"
        if kind == "bifurcation" and ext:
            symm = _find_symmetry(plane, y0, phi, sp0.param, mu0, A)
            if symm is None:
                if method == "extended":
                    raise RuntimeError("trace_special_point: the bifurcation breaks no symmetry of the problem "
                                       "(x → T − x, u → −u): the extended system is singular there; use "
                                       "method='relocate'")
                ext = False
            else:
                sym, S, y0 = symm
                Qs, Qa = _fixed_bases(S, size)
                detail += f"; extended system on Fix(S) × Fix(−S), S: {sym.replace('+', ' and ')}"
        if ext:
            sys_ = _Critical(plane, A, Qs, Qa, Qa.T @ ell)
            X0 = sys_.pack(y0, phi, sp0.param, mu0)
    if method == "relocate" or not ext:
        return _trace_relocate(plane, br, sp0, before, kind, event, lam_range, mu_range, mu0, direction, key, key2,
                               opts, copt, detail, t_start)
    first = _newton(sys_, X0, _row(sys_, "mu", value=mu0), opts)
    if first is None:
        raise RuntimeError(f"trace_special_point: the extended system did not converge at μ₀ = {mu0:g} from the "
                           f"located {name} at λ = {sp0.param:.10g}")
    onset = kind == "event" and name == "onset"
    halves = {}
    for sign in (-1, +1):
        if (sign < 0 and mu0 <= mu_lo) or (sign > 0 and mu0 >= mu_hi):
            halves[sign] = ([], "μ₀ is the end of the range")
            continue
        halves[sign] = _follow_curve(sys_, first, sign, (lam_lo, lam_hi), (mu_lo, mu_hi), opts, spans, onset)
    nodes = list(reversed(halves[-1][0])) + [first] + halves[+1][0]
    return EventCurve(
        kind=name, key=key, key2=key2, mu=np.array([float(n.X[-1]) for n in nodes]),
        lam=np.array([float(n.X[-2]) for n in nodes]), error=np.array([n.error for n in nodes]),
        energy=np.array([n.energy for n in nodes]), tolerance=opts.locate_tol, method="extended",
        cost=np.array([n.its for n in nodes], int), windows=np.array([n.window for n in nodes], int),
        u=np.stack([n.u for n in nodes]), start=len(halves[-1][0]), ends=(halves[-1][1], halves[+1][1]),
        detail=detail, seconds=time.perf_counter() - t_start)


def _null_vector(plane: Plane, y0, sp0, A, mu0):
    """(φ, ℓ): the null vector of K at the located point (bordered by the mode) and ℓ = the mass-weighted mode."""
    fam = plane.fam
    n = fam.n
    if sp0.mode is None:
        raise RuntimeError(f"trace_special_point: the located {sp0.type} has no critical mode")
    mode = np.asarray(sp0.mode, float)[1:-1]
    ell = np.concatenate([fam.mf * mode, np.zeros(len(A))])
    ell /= float(ell[:n] @ mode)
    _, _, _, H, _ = plane.eval(y0, sp0.param, mu0, A)
    K = fam.jacobian(H, A)
    J = sp.bmat([[K, sp.csr_matrix(ell[:, None])], [sp.csr_matrix(ell[None, :]), None]], format="csc")
    rhs = np.zeros(y0.size + 1)
    rhs[-1] = 1.0
    w = lu_solve(J, rhs)
    if w is None:
        phi = np.concatenate([mode, np.zeros(len(A))])
    else:
        phi = w[:-1]
    phi = phi / float(ell @ phi)
    return phi, ell


# ---- re-location per μ ------------------------------------------------------------------

def _trace_relocate(plane, br, sp0, pre, kind, event, lam_range, mu_range, mu0, direction, key, key2, opts, copt,
                    detail, t_start):
    """Re-locate the special point at each μ from the previous one (folds, bifurcations, window events)."""
    lam_lo, lam_hi = lam_range
    want = "event" if kind == "event" else kind
    k0 = sp0.point

    def locate(mu, lam_pred, width, seed):
        """Follow a branch from below the predicted λ* at μ: (λ*, error, point, seed for next, points)."""
        lo, hi = max(lam_lo, lam_pred - width), min(lam_hi, lam_pred + width)
        lam_s = lo if direction > 0 else hi
        try:
            r = follow_branch(lambda lam: plane.problem(lam, mu), lam_s, lo, hi, seed, options=copt,
                              direction=direction)
        except (RuntimeError, ValueError):
            return None
        b = r.branches[0]
        cand = sorted((s for s in r.special_points if s.type == want and s.branch == 0), key=lambda s: abs(s.s))
        if kind == "event" and event == "onset":
            cand = [s for s in cand if _is_onset(b, s)]
        if not cand:
            return None
        s = cand[0]
        return s.param, s.error, b.points[s.point], b.points[0], len(b.points)

    first = (mu0, sp0.param, sp0.error, br.points[k0], 0)
    halves = {}
    M = mu_range[1] - mu_range[0]
    for sign in (-1, +1):
        pts = [(mu0, sp0.param)]
        seed = pre
        out, reason = [], f"{opts.max_points} points"
        dmu = opts.ds * M
        if (sign < 0 and mu0 <= mu_range[0]) or (sign > 0 and mu0 >= mu_range[1]):
            halves[sign] = ([], "μ₀ is the end of the range")
            continue
        while len(out) < opts.max_points:
            if dmu < opts.ds_min * M:
                reason = f"re-location failed near μ = {pts[-1][0]:.8g}"
                break
            mu = pts[-1][0] + sign * dmu
            mu = min(max(mu, mu_range[0]), mu_range[1])
            if len(pts) >= 2:
                (m1, l1), (m2, l2) = pts[-2], pts[-1]
                lam_pred = l2 + (l2 - l1) / (m2 - m1) * (mu - m2)
            else:
                lam_pred = pts[-1][1]
            width = max(opts.relocate_window * (lam_hi - lam_lo),
                        4 * abs(lam_pred - pts[-1][1]))
            got = None
            for _ in range(3):
                got = locate(mu, lam_pred, width, seed)
                if got is not None:
                    break
                width *= 2
            if got is None:
                dmu *= 0.5
                continue
            lam, err, point, seed, cost = got
            out.append((mu, lam, err, point, cost))
            pts.append((mu, lam))
            if mu in mu_range:
                reason = f"reached μ = {mu:g}"
                break
            dmu = min(dmu * opts.grow, opts.ds_max * M)
        halves[sign] = (out, reason)
    return _relocated(event if kind == "event" and event == "onset" else kind, key, key2, halves, first,
                      lambda p: (p.energy, p.u), copt.locate_tol, detail + "; re-located per μ", t_start)


def _relocated(kind: str, key, key2, halves: dict, first: tuple, energy_u, tolerance: float, detail: str,
               t_start: float) -> EventCurve:
    """The EventCurve of a curve re-located point by point: rows (μ, λ, error, point, cost) of the
    two halves around `first`, ``energy_u(point)`` → (energy, u)."""
    rows = list(reversed(halves[-1][0])) + [first] + halves[+1][0]
    eu = [energy_u(r[3]) for r in rows]
    return EventCurve(
        kind=kind, key=key, key2=key2, mu=np.array([r[0] for r in rows]), lam=np.array([r[1] for r in rows]),
        error=np.array([r[2] for r in rows]), energy=np.array([e for e, _ in eu]), tolerance=tolerance,
        method="relocate", cost=np.array([r[4] for r in rows], int), windows=np.full(len(rows), -1),
        u=np.stack([u for _, u in eu]), start=len(halves[-1][0]), ends=(halves[-1][1], halves[+1][1]),
        detail=detail, seconds=time.perf_counter() - t_start)


def _trace_structure(plane, found, name, lam_range, mu_range, mu0, key, key2, opts, t_start):
    """A change of contact structure along λ, bisected per μ from a bracket around the secant prediction."""
    lam_lo, lam_hi = lam_range
    tol = opts.structure_tol
    cost = [0]

    def label(lam, mu, guess):
        cost[0] += 1
        u, f, e = kkt_point(plane, lam, mu, guess)
        return contact_structure(plane.problem(lam, mu), u, f, plane.copt.tol), (u, f, e)

    def bisect(mu, a, b):
        """a, b: (λ, label, state) on two sides of a change; bisect to tol."""
        while abs(b[0] - a[0]) > tol:
            m = 0.5 * (a[0] + b[0])
            lab, st = label(m, mu, a[2] if abs(m - a[0]) <= abs(m - b[0]) else b[2])
            if _structure_change(name, a[1], lab):
                b = (m, lab, st)
            elif _structure_change(name, lab, b[1]) or lab == a[1]:
                a = (m, lab, st)
            else:
                raise RuntimeError(f"the contact structure at λ = {m:g}, μ = {mu:g} is {lab}, "
                                   f"neither side of the bracket ({a[1]}, {b[1]})")
        return a, b

    a, b = bisect(mu0, *found)
    detail = f"contact structure {structure_label(*a[1])} → {structure_label(*b[1])} at λ = {0.5 * (a[0] + b[0]):.8g}"

    def record(mu, a, b, c):
        return (mu, 0.5 * (a[0] + b[0]), 0.5 * abs(b[0] - a[0]), a[2], c, (a, b))

    first = record(mu0, a, b, cost[0])
    M = mu_range[1] - mu_range[0]
    halves = {}
    for sign in (-1, +1):
        if (sign < 0 and mu0 <= mu_range[0]) or (sign > 0 and mu0 >= mu_range[1]):
            halves[sign] = ([], "μ₀ is the end of the range")
            continue
        out, hist = [], [first]
        dmu = opts.ds * M
        reason = f"{opts.max_points} points"
        while len(out) < opts.max_points:
            if dmu < opts.ds_min * M:
                reason = f"the change of structure was not bracketed near μ = {hist[-1][0]:.8g}"
                break
            last = hist[-1]
            mu = min(max(last[0] + sign * dmu, mu_range[0]), mu_range[1])
            if len(hist) >= 2:
                m1, l1, m2, l2 = hist[-2][0], hist[-2][1], last[0], last[1]
                pred = l2 + (l2 - l1) / (m2 - m1) * (mu - m2)
            else:
                pred = last[1]
            width = max(4 * abs(pred - last[1]), opts.relocate_window * (lam_hi - lam_lo), 4 * tol)
            (pa, pb) = last[5]
            side = 1.0 if pb[0] > pa[0] else -1.0          # where pb's structure lies from pa's
            c0 = cost[0]
            ok = None
            wa = wb = width
            a_ = b_ = None
            try:
                # each end moves out while it shows the other side's structure, in while it shows a third
                for _ in range(8):
                    xa = min(max(pred - side * wa, lam_lo), lam_hi)
                    xb = min(max(pred + side * wb, lam_lo), lam_hi)
                    if a_ is None or a_[0] != xa:
                        a_ = (xa, *label(xa, mu, pa[2]))
                    if b_ is None or b_[0] != xb:
                        b_ = (xb, *label(xb, mu, pb[2]))
                    if a_[1] == pa[1] and b_[1] == pb[1]:
                        ok = bisect(mu, a_, b_)
                        break
                    if a_[1] != pa[1]:
                        wa = wa * 2 if a_[1] == pb[1] else wa * 0.5
                    if b_[1] != pb[1]:
                        wb = wb * 2 if b_[1] == pa[1] else wb * 0.5
            except RuntimeError:
                ok = None
            if ok is None:
                dmu *= 0.5
                continue
            rec = record(mu, ok[0], ok[1], cost[0] - c0)
            out.append(rec)
            hist.append(rec)
            if mu in mu_range:
                reason = f"reached μ = {mu:g}"
                break
            dmu = min(dmu * opts.grow, opts.ds_max * M)
        halves[sign] = (out, reason)
    return _relocated(name, key, key2, halves, first, lambda p: (p[2], p[0]), tol, detail + "; bisected per μ",
                      t_start)
