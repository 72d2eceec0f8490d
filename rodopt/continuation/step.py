"""A point under construction and the continuer: predictor, corrector, tangent, location, certificate; in T
across the cells; with an integral constraint; the start."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

import numpy as np
import scipy.sparse as sp

from ..corrector import previous_active
from ..kkt import kkt_residual, polish
from ..mesh import primitive
from ..models import ModelError
from ..solution import Result, Solution
from ..solve import SolverOptions, solve_problem
from ..tolerances import Tolerances
from ..transcribe import Problem
from .options import MAX_LOCATE, STRONG, ContinuationOptions
from .options import THRESHOLDS as TH
from .records import BranchPoint, Event, Located, Pt, Stability, changes
from .families import CELL_EDGE, Carry, CellFamily, DomainFamily, Family, FrozenFamily, IntegralFamily, lu_solve
from .stability import mirror_class, nodal_mode, second_variation


class Continuer:
    """The predictor, corrector, tangent, events and location on one family."""

    def __init__(self, fam: Family):
        self.fam, self.o = fam, fam.opts
        self.escaped = 0.0          # max |u| of the last corrector point refused as an escape
        self.escape_limit = math.inf    # the bound it exceeded
        self.progress = None        # follow_branch's progress callback, or None
        self.done = [0, {}]         # points and special points (by type) of the halves finished
        self.branch = 0             # the branch being followed
        self.invalid = None         # (λ, why) of the last corrector point where the model is not valid
        self.clipped: dict = {}     # {bound: note} of a range clipped where the model stops being valid
        self.valid_on: dict = {}    # {id(model): (model, lo, hi)}: a range of u the model is valid on

    def model_fault(self, lam: float, lo: float, hi: float) -> str | None:
        """Why the model at λ is not valid on [lo, hi] of u (a(u) ≤ 0 or a value not finite), or None.

        A KKT point of such a problem is no minimizer of anything (where a changes sign the energy is
        unbounded below), so the walk goes no further than where the model is valid on the point's
        range of u.  Sampled as :meth:`rodopt.models.Model.check` samples it."""
        try:
            model = self.fam.problem_at(float(lam)).model
        except ModelError as exc:           # the family refuses λ itself (a preset's parameter range)
            return str(exc)
        known = self.valid_on.get(id(model))
        if known is not None and known[0] is model and known[1] <= lo and hi <= known[2]:
            return None             # the same model (in T, in the end values) on a range already checked
        try:
            model.check(lo, hi, samples=TH.model_samples)
        except ModelError as exc:
            return str(exc)
        if known is not None and known[0] is model and lo <= known[2] and known[1] <= hi:
            lo, hi = min(lo, known[1]), max(hi, known[2])
        if len(self.valid_on) > 64:
            self.valid_on.clear()
        self.valid_on[id(model)] = (model, lo, hi)
        return None

    def valid_bound(self, lam0: float, bound: float, u: np.ndarray) -> tuple[float, str | None]:
        """`bound`, or the last λ between lam0 and it at which the model is valid on the range of `u`
        (bisection), with a note saying why the range ends there."""
        lo, hi = float(np.min(u)), float(np.max(u))
        fault = self.model_fault(bound, lo, hi)
        if fault is None:
            return bound, None
        good, bad = float(lam0), float(bound)
        for _ in range(TH.model_bisections):
            mid = 0.5 * (good + bad)
            why = self.model_fault(mid, lo, hi)
            if why is None:
                good = mid
            else:
                bad, fault = mid, why
        return good, (f"the range is clipped at λ = {good:.10g}: the model is not valid beyond it on the start's "
                      f"range of u [{lo:.6g}, {hi:.6g}] ({fault}, at λ = {bad:.10g})")

    # -- the family of a point.  On a fixed mesh there is one; continuation in T (:class:`TContinuer`)
    # has one per cell of the mesh, and each point is analysed, certified and recorded on its own.
    def fam_of(self, p: Pt) -> Family:
        return p.fam if p.fam is not None else self.fam

    def enter(self, p: Pt) -> None:
        """Make p's family the one the next steps are taken on (nothing to do on a fixed mesh)."""

    def starts(self, p: Pt) -> np.ndarray:
        """The window starts at p."""
        return self.fam_of(p).starts_at(p.lam)

    def hop(self, p0: Pt, ds: float, lam_lo: float, lam_hi: float):
        """What a step from p0 does about a cell boundary of the mesh: None on a fixed mesh (see
        :meth:`TContinuer.hop`)."""
        return None

    def family_key(self, p: Pt):
        """What identifies p's family in the journal (None: the one family)."""
        return None

    def family_for(self, key) -> Family:
        return self.fam

    def result_family(self) -> Family:
        """The family whose mesh the result reports (the start's)."""
        return self.fam

    def report(self, pts: list, specials: list, lam: float) -> None:
        """Call the progress callback with the counts so far (nothing without one)."""
        if self.progress is None:
            return
        types = dict(self.done[1])
        for s in specials:
            types[s.type] = types.get(s.type, 0) + 1
        self.progress({"points": self.done[0] + len(pts), "special_points": sum(types.values()),
                       "types": types, "param": float(lam), "branch": self.branch})

    # -- pieces of z
    def split(self, z, A):
        n = self.fam.n
        return z[:n], z[n:n + len(A)], float(z[-1])

    def converged(self, r, g, n):
        return self.o.newton.converged(float(np.abs(r).max()), float(np.abs(g).max()) if g.size else 1.0) \
            if r.size else True

    def correct(self, z0, t0, ds, A, lam_fixed: bool = False) -> Pt | None:
        """Newton from z0 + ds t0 on [G; ⟨t0, z − z0⟩ − ds] (or on G with λ fixed)."""
        fam = self.fam
        n = fam.n
        z = z0 + ds * t0 if t0 is not None else z0.copy()
        wt = fam.weights(len(A)) * t0 if t0 is not None else None
        prev = np.inf
        for it in range(self.o.max_newton + 1):
            v, f, lam = self.split(z, A)
            try:
                r, e, g, H, u = fam.residual(v, f, lam, A)
            except (ModelError, RuntimeError, FloatingPointError):     # the model refuses λ, or CasADi fails
                return None
            arc = np.array([]) if lam_fixed else np.array([wt @ (z - z0) - ds])
            full = np.concatenate([r, arc])
            size = float(np.abs(full).max()) if full.size else 0.0
            if not np.isfinite(size) or size > TH.newton_divergence * max(prev, 1.0):
                return None
            if self.converged(full, g, n) and (it > 0 or size == 0.0):
                u_abs = float(np.abs(u).max())
                bound = fam.escape_bound(lam, u_abs)
                if u_abs > bound:
                    self.escaped, self.escape_limit = u_abs, bound
                    return None
                if not fam.admits(lam):         # in T: beyond the part of the cell this family serves
                    return None
                return Pt(z, A, e, g, H, u, its=it, fam=fam)
            if it == self.o.max_newton:
                return None
            prev = min(prev, size)
            if lam_fixed:
                dz = lu_solve(fam.jacobian(H, A, lam=lam), -r)
                if dz is None:
                    return None
                z = z.copy()
                z[:-1] += dz
            else:
                col = fam.r_lam_newton(v, f, lam, A, r)
                dz = lu_solve(fam.jacobian(H, A, col, wt, lam=lam), -full)
                if dz is None:
                    return None
                z = z + dz
        return None

    def tangent(self, p: Pt, t_prev: np.ndarray) -> np.ndarray | None:
        """The unit tangent at p with ⟨t_prev, t⟩ > 0."""
        fam = self.fam_of(p)
        v, f, lam = p.z[:fam.n], p.z[fam.n:fam.n + len(p.A)], float(p.z[-1])
        w = fam.weights(len(p.A))
        col = fam.r_lam(v, f, lam, p.A)
        rhs = np.zeros(p.z.size)
        rhs[-1] = 1.0
        t = lu_solve(fam.jacobian(p.H, p.A, col, w * t_prev, lam=lam), rhs)
        if t is None:
            return None
        return t / math.sqrt(float(t @ (w * t)))

    def event_rates(self, q: Pt, closed, opened) -> np.ndarray:
        """d f_j/ds of the windows that closed and dB_i/ds of those that opened, along q's tangent."""
        fam = self.fam_of(q)
        n = fam.n
        pos = {int(w): k for k, w in enumerate(q.A)}
        lam = q.lam
        dends = fam.dends(lam)
        tu = np.concatenate([[dends[0] * q.t[-1]], q.t[:n], [dends[1] * q.t[-1]]])
        df = [q.t[n + pos[int(j)]] for j in closed]
        W, dW = fam.W_at(lam), fam.dW(lam)
        # dB/ds = W du/ds, plus (∂W/∂λ) u dλ/ds where the windows move with λ (in T)
        dB = [float((W[int(i)] @ tu)[0]) + (float((dW[int(i)] @ q.u)[0]) * q.t[-1] if dW is not None else 0.0)
              for i in opened]
        out = np.array(df + dB, float)
        scale = max(1.0, float(np.abs(q.t).max()))
        out[np.abs(out) <= TH.rate_zero * scale] = 0.0
        return out

    def dot(self, a, b, A) -> float:
        return float(a @ (self.fam.weights(len(A)) * b))

    def remap(self, z: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """z (or a tangent) from active set A to B: multipliers by window, new ones zero."""
        fam = self.fam
        n = fam.n
        full = np.zeros(fam.M)
        full[A] = z[n:n + len(A)]
        return np.concatenate([z[:n], full[B], z[-1:]])

    # -- the analysis of a point
    def tols(self, p: Pt) -> Tolerances:
        fam = self.fam_of(p)
        x = fam.x_at(p.lam)
        return Tolerances.for_solution(self.o.tol, x, p.u, primitive(x, p.u), h=fam.mesh.h)

    def B(self, p: Pt) -> np.ndarray:
        return self.fam_of(p).W_at(p.lam) @ p.u

    def analyse(self, p: Pt, vectors: bool = False) -> Stability:
        fam = self.fam_of(p)
        f = p.f_all(fam.M)
        active = np.zeros(fam.M, bool)
        active[p.A] = True
        if p.stab is not None and (not vectors or (p.spec is not None and "P" in p.spec)):
            return p.stab
        stab, spec = second_variation(p.H, fam.Wf_at(p.lam), fam.mf, f, self.B(p), active, fam.kind, self.tols(p),
                                       self.o, vectors=vectors)
        p.stab, p.spec = stab, spec
        return stab

    def certify(self, p: Pt) -> tuple[bool, tuple, dict]:
        fam = self.fam_of(p)
        prob = fam.problem(p.lam)
        f = p.f_all(fam.M)
        res = kkt_residual(prob, p.u, f, p.g)
        t = self.tols(p)
        fmax = float(np.abs(f).max()) if f.size else 0.0
        per_node = res["stationarity"] * float(prob.mesh.cells.mean())
        checks = [("feasibility", res["primal"], t.feasibility),
                  ("stationarity", per_node, self.o.tol * max(1.0, fmax, float(np.abs(p.g).max())))]
        if fam.kind == ">=":
            checks += [("multiplier signs", res["dual"], t.multiplier_sign(fmax)),
                       ("complementarity", res["complementarity"], t.complementarity(fmax))]
        fails = tuple(name for name, val, lim in checks if not val <= lim)
        return not fails, fails, res

    def record(self, p: Pt, kind: str = "regular") -> BranchPoint:
        fam = self.fam_of(p)
        if p.stab is None:
            self.analyse(p)
        ok, fails, res = self.certify(p)
        active = np.zeros(fam.M, bool)
        active[p.A] = True
        return BranchPoint(param=p.lam, s=p.s, u=p.u.copy(), force=p.f_all(fam.M), B=self.B(p), active=active,
                           energy=float(p.e), dparam_ds=float(p.t[-1]) if p.t is not None else math.nan,
                           stability=p.stab, certified=ok, failed=fails, residual=res, newton_iterations=p.its,
                           kind=kind)

    # -- event functions
    def violations(self, p: Pt) -> tuple[np.ndarray, np.ndarray]:
        """(windows of A with a negative multiplier, windows outside A with negative B)."""
        fam = self.fam_of(p)
        if fam.kind != ">=" or fam.M == 0:
            return np.zeros(0, int), np.zeros(0, int)
        t = self.tols(p)
        f = p.f_all(fam.M)
        B = self.B(p)
        inA = np.zeros(fam.M, bool)
        inA[p.A] = True
        drop = np.flatnonzero(inA & (f < -t.multiplier_sign(float(np.abs(f).max()))))
        enter = np.flatnonzero(~inA & (B < -t.feasibility))
        return drop, enter

    def step_to(self, p0: Pt, sigma: float, tangent: bool = False, stab: bool = False) -> Pt | None:
        """The point at pseudo-arclength sigma from p0 along its tangent, with its tangent and stability."""
        q = self.correct(p0.z, p0.t, sigma, p0.A)
        return None if q is None else self.finish(q, p0, sigma, tangent, stab)

    def finish(self, q: Pt, p0: Pt, sigma: float, tangent: bool, stab: bool) -> Pt | None:
        """q, corrected at arclength sigma from p0: its s, its tangent (oriented by p0's) and stability."""
        q.s = p0.s + sigma
        if tangent or stab:
            q.t = self.tangent(q, p0.t)
            if q.t is None:
                return None
        if stab:
            self.analyse(q)
        return q

    def locate(self, p0: Pt, p1: Pt, ds: float, phi, tangent=False, stab=False, kind="root", prefer="best"):
        """Illinois in σ ∈ (0, ds) for phi(point) = 0 (phi(p0), phi(p1) of opposite signs).

        Returns (point, error bound on λ, (pa, pb)) with [pa, pb] the final bracket.  For kind
        ``'fold'`` the bound is max ``|dλ/ds|`` × bracket in s, else the bracket in λ.  `prefer`
        ``'before'`` returns the bracket end on p0's side (an event point that is still a KKT point
        of the old active set), ``'best'`` the end with the smaller ``|phi|``.
        """
        a, b, pa, pb = 0.0, ds, p0, p1
        va, vb = phi(p0), phi(p1)
        fa, fb = va, vb                         # Illinois-weighted copies

        def bound():
            if kind == "fold":
                return max(abs(va), abs(vb)) * (b - a)
            return abs(pb.lam - pa.lam)
        side = 0
        for _ in range(MAX_LOCATE):
            if bound() <= self.o.locate_tol or b - a <= TH.bracket_floor * max(1.0, ds):
                break
            c = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
            c = min(max(c, a + TH.secant_margin * (b - a)), b - TH.secant_margin * (b - a))
            q = self.step_to(p0, c, tangent, stab)
            if q is None:
                c = 0.5 * (a + b)
                q = self.step_to(p0, c, tangent, stab)
                if q is None:
                    break
            vc = phi(q)
            if vc == 0.0:
                a = b = c
                pa = pb = q
                va = vb = 0.0
                break
            if np.sign(vc) == np.sign(va):
                a, pa, va, fa = c, q, vc, vc
                if side == -1:
                    fb *= 0.5
                side = -1
            else:
                b, pb, vb, fb = c, q, vc, vc
                if side == +1:
                    fa *= 0.5
                side = +1
        err = float(bound())
        if prefer == "before":
            best = pa if pa is not p0 else pb
        else:
            best = pa if (abs(va) <= abs(vb) and pa is not p0) else pb
        return best, err, (pa, pb)


class TContinuer(Continuer):
    """Continuation in T: a :class:`CellFamily` per cell of the mesh, steps that stop at the edge
    of a cell, and the point carried over each boundary onto the next cell's mesh (:meth:`hop`)."""

    def __init__(self, dom: DomainFamily, lam0: float, opts: ContinuationOptions):
        self.dom, self._opts = dom, opts
        self.families: dict = {}
        self.aim = None             # (p0, σ): the step from p0 that ends at the edge of its cell
        self.no_cross = None        # a point whose crossing failed once
        self.predicted = None       # the last land's predictor on the new cell (fam, T1, z, A)
        if lam0 <= dom.h * (1 + CELL_EDGE):
            raise ValueError(f"continuation in T: T = {lam0!r} must be above h = {dom.h:g} (the mesh of T < h "
                             "has no free node)")
        fam = self.family_at(lam0)
        super().__init__(fam)
        self.lam0 = float(lam0)

    # -- families
    def family_at(self, T: float) -> Family:
        h = self.dom.h
        k = round(T / h)
        if abs(T - k * h) < TH.boundary_zone * CELL_EDGE * h:
            return self.family_for(("at", float(T)))
        return self.family_for(("cell", int(math.floor(T / h))))

    def family_for(self, key) -> Family:
        if key is None:
            return self.fam
        key = (str(key[0]), int(key[1]) if key[0] == "cell" else float(key[1]))
        fam = self.families.get(key)
        if fam is None:
            fam = (CellFamily(self.dom, key[1], self._opts) if key[0] == "cell" else
                   FrozenFamily(self.dom, key[1], self._opts))
            self.families[key] = fam
        return fam

    def family_key(self, p: Pt):
        return list(self.fam_of(p).key)

    def enter(self, p: Pt) -> None:
        if p.fam is None:
            p.fam = self.fam
        self.fam = p.fam

    def result_family(self) -> Family:
        # the mesh of the start's own T (a cell family's data are those at the middle of its cell)
        return self.family_for(("at", self.lam0))

    # -- the corrector
    def converged(self, r, g, n):
        if super().converged(r, g, n):
            return True
        if not r.size or float(np.abs(r).max()) > TH.floor_test:     # far above any rounding floor
            return False
        fl = self.fam.floor
        if fl is None or fl.size > r.size:
            return False
        lim = self.o.newton_tol * max(1.0, float(np.abs(g).max()) if g.size else 1.0)
        return bool(np.all(np.abs(r[:fl.size]) <= lim + fl) and np.all(np.abs(r[fl.size:]) <= lim))

    def correct(self, z0, t0, ds, A, lam_fixed: bool = False) -> Pt | None:
        q = super().correct(z0, t0, ds, A, lam_fixed)
        if q is None or lam_fixed or self._met(q):
            return q
        # Converged only to the rounding of T (the floor): T now fixed, one Newton step more takes the
        # residual down to that of u, which the certificate asks for
        return super().correct(q.z, None, 0.0, A, lam_fixed=True) or q

    def _met(self, q: Pt) -> bool:
        """Whether the corrector's point meets the plain tolerance (without the rounding floor)."""
        v, f, lam = self.split(q.z, q.A)
        return Continuer.converged(self, self.fam.residual(v, f, lam, q.A)[0], q.g, self.fam.n)

    def step_to(self, p0: Pt, sigma: float, tangent: bool = False, stab: bool = False) -> Pt | None:
        if self.aim is None or self.aim[0] is not p0 or sigma != self.aim[1]:
            return super().step_to(p0, sigma, tangent, stab)
        # the step to the edge of the cell: T fixed there, from the tangent's predictor
        q = self.correct(p0.z, p0.t, sigma, p0.A, lam_fixed=True)
        if q is None:
            return None
        dz = q.z - (p0.z + sigma * p0.t)
        if self.dot(dz, dz, p0.A) > (TH.edge_distance * sigma) ** 2:
            # far off the predictor: with T fixed the corrector skips what the branch does in between
            # (simple model, T = 4.25 → 4.2999 at 20 per turn: a multiplier at 0.7 came back at −22,
            # past the event where it crossed 0, which the arclength steps then find)
            return None
        return self.finish(q, p0, sigma, True, stab)

    def record(self, p: Pt, kind: str = "regular") -> BranchPoint:
        fam = self.fam_of(p)
        return replace(super().record(p, kind), mesh=fam.mesh_at(p.lam), windows=fam.pairs)

    # -- the cell boundaries
    def hop(self, p0: Pt, ds: float, lam_lo: float, lam_hi: float):
        """What the step from p0 does about the boundary of its cell, as ``(what, value)`` or None.

        ``('ds', σ)``: the step σ that ends at the edge of the cell (T fixed there: ``step_to``);
        ``('crossed', (q, special or None, next step))``: p0 was at the edge, q is the point
        carried onto the next cell's mesh; ``('end', q)``: the range ends between the two edges,
        q is its end point; ``('stop', reason)``; None: a step inside the cell.
        """
        self.aim = None
        fam = self.fam_of(p0)
        if p0.t is None or p0.t[-1] == 0.0:
            return None
        tT, T0 = float(p0.t[-1]), p0.lam
        d = 1 if tT > 0 else -1
        bound = lam_hi if d > 0 else lam_lo
        h = self.dom.h
        if isinstance(fam, FrozenFamily):
            return self.leave(p0, d, h * round(T0 / h), bound, ds)
        b = fam.hi if d > 0 else fam.lo
        dist, edge = d * (b - T0), fam.edge
        if d * (bound - b) <= -edge:
            return None                 # the range ends inside this cell: the regular end of the range
        if dist <= 1.5 * edge:
            return self.leave(p0, d, b, bound, ds)
        if d * tT * ds > dist - edge:
            sigma = (dist - edge) / abs(tT)
            self.aim = (p0, sigma)
            return ("ds", sigma)
        return None

    def leave(self, p0: Pt, d: int, b: float, bound: float, ds: float):
        """p0 at the edge of its cell (or on a frozen mesh at b): the point beyond b, or the end."""
        h = self.dom.h
        edge = CELL_EDGE * h
        target = b + d * edge
        if d * (bound - target) < 0:            # the range ends between the edges: its end point
            got = self.land(p0, self.family_at(bound), bound)
            if got is None:
                return ("stop", f"no KKT point at the end of the range, λ = {bound:.10g}, from λ = {p0.lam:.10g} "
                                f"(next to the cell boundary T = {b:.10g} of the mesh)")
            return ("end", got[0])
        cell = int(round(b / h)) + (0 if d > 0 else -1)
        if cell < 1:
            return ("stop", f"reached the first cell of the mesh (T = {b:.10g} = h): below it there is no free node")
        if self.no_cross is p0:
            # the crossing failed from here: regular steps go on in the cell (a fold just before its
            # edge is found so), until they too come to nothing
            if ds < 4 * self.o.ds_min:
                return ("stop", f"the branch does not cross the cell boundary T = {b:.10g} of the mesh at "
                                f"λ = {p0.lam:.10g} (it may turn within {2 * edge:.2g} of it)")
            return None
        got = self.land(p0, self.family_for(("cell", cell)), target)
        if got is None:
            self.no_cross = p0
            return None
        q, sp_ = got
        # the next step: what crosses two cells at q's slope (cut at the next edge anyway).  Not the
        # step before the edge cut it: from q alone, a resumed run (the journal restarts at q) takes the
        # same steps; and across the boundary the tangent can turn (a contact interval's forces move
        # fast near a cell's ends), so the step before is no better a guess
        ds_next = min(self.o.ds_max, max(2 * h / max(abs(float(q.t[-1])), TH.slope_floor), 4 * self.o.ds_min))
        old = self.fam_of(p0)
        if isinstance(old, CellFamily) and old is not q.fam:
            old.clear()
        return ("crossed", (q, sp_, ds_next))

    def land(self, p0: Pt, fam1: Family, T1: float):
        """The KKT point of fam1 at (about) T1 next to p0, with its tangent oriented along p0's, and the
        special point of the boundary (an event, a fold, a bifurcation between p0 and it), or None.

        p0 is carried onto fam1's mesh (:class:`Carry`) and corrected there from its tangent's
        predictor: at T1 fixed, or near a fold (|dT/ds| < 1/4 in the unit tangent) with the arclength
        row along the carried tangent, which still finds the branch where T hardly moves.  Windows
        that the carried forces leave violated go in or out in active-set rounds at the point's T
        (:func:`settle`): an event between p0 and the point when a pair of windows changes."""
        fam0 = self.fam_of(p0)
        n0 = fam0.n
        T0 = p0.lam
        t0 = p0.t
        tT = float(t0[-1])
        if fam1 is fam0:                        # the end of the range inside p0's own cell
            self.fam = fam0
            q = self.correct(p0.z, t0, (T1 - T0) / tT, p0.A, lam_fixed=True)
            if q is None:
                return None
            q.t = self.tangent(q, t0)
            if q.t is None:
                return None
            q.s = p0.s + abs(T1 - T0) / max(abs(tT), TH.slope_floor)
            self.analyse(q)
            return q, None
        x0 = fam0.x_at(T0)
        p1 = fam1.problem(T1)
        carry = Carry(self.dom.h, x0, T0, fam0.pairs, fam1.x_at(T1), T1, fam1.pairs)
        u1 = carry.nodal(p0.u, (p1.u_left, p1.u_right))
        tu1 = carry.nodal(np.concatenate([[0.0], t0[:n0], [0.0]]), None)
        f0 = p0.f_all(fam0.M)
        active0 = np.zeros(fam0.M, bool)
        active0[p0.A] = True
        f1, a1 = carry.windows(f0, active0)
        A1 = np.flatnonzero(a1)
        self.fam = fam1
        # the old tangent on the new mesh, its multiplier part (which jumps: the pairs swap) left out
        t1 = np.concatenate([tu1[1:-1], np.zeros(A1.size), [tT]])
        t1 = t1 / math.sqrt(self.dot(t1, t1, A1))
        z1 = np.concatenate([u1[1:-1], f1[A1], [T0]])
        if isinstance(fam1, CellFamily):       # the predictor at T1 on fam1's mesh (a natural step checks it)
            zp = z1 + (T1 - T0) / t1[-1] * t1
            self.predicted = (fam1, T1, zp, A1)
        if isinstance(fam1, CellFamily):
            sigma = (T1 - T0) / t1[-1]
            if abs(t1[-1]) >= TH.crossing_slope:
                # well away from a fold: T held at T1 from the predictor (no rounding of T to polish off)
                q = self.correct(z1, t1, sigma, A1, lam_fixed=True)
            else:
                # near a fold the arclength row, along the carried tangent; when dT/ds is that small the
                # arclength to the next cell is long, and then it is not a crossing
                q = self.correct(z1, t1, sigma, A1) if abs(sigma) <= self.o.ds_max else None
        else:
            z1[-1] = T1
            q = self.correct(z1, None, 0.0, A1, lam_fixed=True)
        if q is None:
            self.fam = fam0
            return None
        sp_ = None
        drop, enter = self.violations(q)
        if drop.size or enter.size:
            try:
                q = settle(self, q.lam, q.u, q.f_all(fam1.M))
            except RuntimeError:
                self.fam = fam0
                return None
            # an event between p0 and q is a pair of windows (a cluster) that closes or opens: which of the
            # two windows of a pair carries the force is no event (from a merged mesh the map puts it on both)
            at = fam1.starts_at(q.lam)
            cl = np.rint(at / self.dom.h).astype(int)
            before, after = set(cl[A1].tolist()), set(cl[q.A].tolist())
            opened = [int(k) for k in np.setdiff1d(A1, q.A) if cl[k] not in after]
            closed = [int(k) for k in np.setdiff1d(q.A, A1) if cl[k] not in before]
            if opened or closed:
                ev = Event("cell", q.lam, abs(q.lam - T0), opened=changes(at, opened), closed=changes(at, closed),
                           boundary=0.5 * (T0 + q.lam))
                sp_ = Located("event", q, ev.error, detail=ev.words(), windows=ev.windows, event=ev)
            t1 = self.remap(t1, A1, q.A)
        if isinstance(fam1, CellFamily):
            q.t = self.tangent(q, t1)
            if q.t is None:
                self.fam = fam0
                return None
        else:
            q.t = t1                            # a frozen mesh has no tangent of its own: p0's carried over
        du = q.u - carry.nodal(p0.u, (p1.u_left, p1.u_right))
        q.s = p0.s + math.sqrt(float(fam1.mf @ du[1:-1] ** 2) + (q.lam - T0) ** 2)
        s0, s1 = self.analyse(p0), self.analyse(q)
        err = abs(q.lam - T0)
        if sp_ is None and isinstance(fam1, CellFamily) and not isinstance(fam0, FrozenFamily) and \
                np.sign(q.t[-1]) != np.sign(tT):
            sp_ = Located("fold", q, err, detail=f"dλ/ds changes sign across the cell boundary of the mesh "
                           f"(Morse index {s0.morse_index} → {s1.morse_index})")
        elif sp_ is None and not isinstance(fam0, FrozenFamily) and isinstance(fam1, CellFamily) and (
                s0.morse_index != s1.morse_index or s0.face_index != s1.face_index):
            self.analyse(q, vectors=True)
            space, key = ("P", "P") if s0.morse_index != s1.morse_index else ("face", "L")
            mu, V = q.spec[key]
            j = int(np.argmin(np.abs(mu)))
            mode = nodal_mode(V[:, j])
            S = q.spec["strong"]
            sp_ = Located("bifurcation", q, err, detail=f"index {s0.morse_index} → {s1.morse_index} on P "
                           f"(face {s0.face_index} → {s1.face_index}) across the cell boundary of the mesh",
                           symmetry=mirror_class(fam1.x, q.u, mode, fam1.mass), eigenvalue=float(mu[j]), space=space,
                           mode=mode, old_tangent=q.t,
                           new_A=S if space == "P" else np.union1d(S, q.spec["weak"]).astype(int))
        return q, sp_


def make_continuer(problem_at: Callable[[float], Problem], lam0: float, opts: ContinuationOptions) -> Continuer:
    """The continuer of a family: cell by cell for a :class:`DomainFamily`, else on its fixed mesh."""
    if isinstance(problem_at, DomainFamily):
        return TContinuer(problem_at, float(lam0), opts)
    p0 = problem_at(float(lam0))
    if isinstance(p0, Problem) and p0.integrals:
        return IntegralContinuer(IntegralFamily(problem_at, lam0, opts))
    return Continuer(Family(problem_at, lam0, opts))


# ---- the start -----------------------------------------------------------------------

def settle(c: Continuer, lam: float, u: np.ndarray, f0: np.ndarray | None, max_rounds: int = 30,
            A0: np.ndarray | None = None) -> Pt:
    """The exact KKT point at λ near (u, f0): Newton on an active set (`A0`, else the windows f0 carries),
    windows in and out until it settles."""
    fam = c.fam
    x, starts = fam.x_at(lam), fam.starts_at(lam)
    if A0 is not None:
        A = np.asarray(A0, int)
    elif fam.kind == "=":
        A = np.arange(fam.M)
    elif fam.kind == ">=" and f0 is not None and f0.size and np.any(f0 > 0):
        fake = Solution(x=x, u=u, zeta=primitive(x, u), window_start=starts,
                        window_end=x[fam.pairs[:, 1]], B=fam.W_at(lam) @ u, force=f0, energy=0.0,
                        result=Result.SUCCESS, status="", iterations=0, build_seconds=0.0, solve_seconds=0.0,
                        tol=c.o.tol, per_turn=fam.mesh.per_turn)
        A = np.flatnonzero(previous_active(fake))
    else:
        A = np.zeros(0, int)
    f_start = np.zeros(fam.M) if f0 is None or not np.asarray(f0).size else np.asarray(f0, float)
    seen = set()
    for _ in range(max_rounds):
        z = np.concatenate([u[1:-1], f_start[A], [lam]])
        p = c.correct(z, None, 0.0, A, lam_fixed=True)
        if p is None:
            raise RuntimeError(f"continuation start: Newton did not converge at λ = {lam:g} on an active set "
                               f"of {A.size} windows")
        drop, enter = c.violations(p)
        if not drop.size and not enter.size:
            return p
        B = c.B(p)
        f = p.f_all(fam.M)
        new = np.setdiff1d(A, drop)
        if enter.size:                                  # the most violated window of each run
            runs = np.split(enter, np.flatnonzero(np.diff(starts[enter]) > 1.5 * fam.mesh.h) + 1)
            new = np.union1d(new, [r[np.argmin(B[r])] for r in runs])
        key = new.tobytes()
        if key in seen:
            raise RuntimeError("continuation start: the active set cycled")
        seen.add(key)
        A, u, f_start = new, p.u, f
    raise RuntimeError(f"continuation start: no settled active set in {max_rounds} rounds")


def start_point(c: Continuer, lam0: float, start, solver: SolverOptions | None) -> Pt:
    fam = c.fam
    if start is None:
        start = solve_problem(fam.problem(lam0), solver or SolverOptions(tol=c.o.tol))
        if not start.success:
            raise RuntimeError(f"continuation start: IPOPT failed at λ = {lam0:g} ({start.status})")
    if isinstance(start, Solution) or hasattr(start, "force"):
        u = np.asarray(start.u, float).copy()
        f0 = np.asarray(start.force, float)
        if u.shape != fam.x.shape:
            raise ValueError("continuation start: the solution is on another mesh")
        tail = (f0 != 0) & (f0 <= TH.multiplier_tail * f0.max()) if f0.size else np.zeros(0, bool)
        if fam.kind == ">=" and f0.size and np.any(f0 > 0) and tail.any():
            x = fam.x_at(lam0)
            prob = fam.polish_problem(lam0, start)
            kp = None if prob is None else polish(prob, u, f0, Tolerances.for_solution(c.o.tol, x, u, primitive(x, u),
                                                                                      h=fam.mesh.h))
            if kp is not None and kp.converged:
                u, f0 = kp.u, kp.force
    else:
        u = np.asarray(start, float).copy()
        if u.shape != fam.x.shape:
            raise ValueError(f"continuation start: an array of shape {u.shape}, the mesh has {fam.x.shape}")
        f0 = None
    p = fam.problem(lam0)
    u[0], u[-1] = p.u_left, p.u_right
    return settle(c, lam0, u, f0)


class IntegralContinuer(Continuer):
    """:class:`Continuer` on an :class:`IntegralFamily`: z carries τ before λ.

    The corrector, tangent, events and location are the fixed mesh's; what differs: the
    multipliers handed to the family include τ (:meth:`split`), a z or tangent without τ (built by
    the event code from f_A) gets it inserted (:meth:`correct`), the length row is an equality row
    held in the second variation (:meth:`analyse`: ∇Q_h is one more strongly active row, so the
    Morse index is that of the constrained problem), and the certificate checks Q_h(u) = L.
    """

    def split(self, z, A):
        n = self.fam.n
        return z[:n], z[n:-1], float(z[-1])

    def _with_tau(self, z: np.ndarray, A) -> np.ndarray:
        n, m = self.fam.n, len(A)
        if z.size != n + m + 1:
            return z
        v, f, lam = z[:n], z[n:n + m], float(z[-1])
        return np.concatenate([v, f, [self.fam.tension(v, f, lam, A), lam]])

    def correct(self, z0, t0, ds, A, lam_fixed: bool = False) -> Pt | None:
        z0 = self._with_tau(np.asarray(z0, float), A)
        if t0 is not None and t0.size == z0.size - 1:
            t0 = np.insert(t0, t0.size - 1, 0.0)
        return super().correct(z0, t0, ds, A, lam_fixed)

    def tangent(self, p: Pt, t_prev: np.ndarray) -> np.ndarray | None:
        fam = self.fam_of(p)
        v, f, lam = self.split(p.z, p.A)
        if t_prev.size == p.z.size - 1:
            t_prev = np.insert(t_prev, t_prev.size - 1, 0.0)
        w = fam.weights(len(p.A))
        rhs = np.zeros(p.z.size)
        rhs[-1] = 1.0
        t = lu_solve(fam.jacobian(p.H, p.A, fam.r_lam(v, f, lam, p.A), w * t_prev, lam=lam), rhs)
        if t is None:
            return None
        return t / math.sqrt(float(t @ (w * t)))

    def remap(self, z: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        n = self.fam.n
        if z.size != n + len(A) + 2:
            return super().remap(z, A, B)
        full = np.zeros(self.fam.M)
        full[A] = z[n:n + len(A)]
        return np.concatenate([z[:n], full[B], z[n + len(A):]])

    def analyse(self, p: Pt, vectors: bool = False) -> Stability:
        if p.stab is not None and (not vectors or (p.spec is not None and "P" in p.spec)):
            return p.stab
        fam = self.fam_of(p)
        f = p.f_all(fam.M)
        active = np.zeros(fam.M, bool)
        active[p.A] = True
        t = self.tols(p)
        fmax = float(np.abs(f).max()) if f.size else 0.0
        # the length row as one more strongly active row: its "force" is above the strong threshold
        # and, being max(fmax, …), leaves the thresholds of the windows as they were
        f_q = max(fmax, 2.0 * max(t.multiplier_sign(fmax), STRONG * fmax))
        Wf = sp.vstack([fam.Wf_at(p.lam), sp.csr_matrix(p.H.gQ[1:-1].reshape(1, -1))]).tocsr()
        stab, spec = second_variation(p.H, Wf, fam.mf, np.append(f, f_q), np.append(self.B(p), 0.0),
                                       np.append(active, True), fam.kind, t, self.o, vectors=vectors)
        p.stab, p.spec = stab, spec
        return stab

    def report_of(self, p: Pt) -> dict:
        fam = self.fam_of(p)
        con = fam.constraint(p.lam)
        return {con.name: {"value": float(con.value), "achieved": float(con.cells(fam.mesh, p.u).sum()),
                           "tension": float(p.z[-2])}}

    def certify(self, p: Pt) -> tuple[bool, tuple, dict]:
        ok, fails, res = super().certify(p)
        fam = self.fam_of(p)
        con = fam.constraint(p.lam)
        (name, rep), = self.report_of(p).items()
        gap = abs(rep["achieved"] - rep["value"])
        res = {**res, name: gap}
        if not con.feasible(fam.mesh, p.u, rep, self.o.tol):
            fails, ok = fails + (name,), False
        return ok, fails, res

    def record(self, p: Pt, kind: str = "regular") -> BranchPoint:
        return replace(super().record(p, kind), constraints=self.report_of(p))

    def mode_direction(self, q: Pt, A: np.ndarray, phi: np.ndarray, eigenvalue: float | None) -> np.ndarray:
        """The critical mode φ with its multipliers (windows of A and τ) and dλ = 0, for a branch switch."""
        fam = self.fam
        rhs = q.H[1:-1, 1:-1] @ phi - (eigenvalue or 0.0) * fam.mf * phi
        C = np.vstack([fam.Wf_at(q.lam)[A].toarray(), q.H.gQ[1:-1].reshape(1, -1)])
        y = np.linalg.lstsq(C.T, rhs, rcond=None)[0]
        return np.concatenate([phi, y, [0.0]])
