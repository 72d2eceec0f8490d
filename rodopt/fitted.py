"""A structure-fitted discretization: the atoms of f on nodes that move with the solution.

Why.  On a fixed shift-closed mesh the atoms of f sit on nodes (or split over two), so as T or
a parameter moves, each atom hops from node to node and every hop changes the discrete active
set although nothing happens to the rod; the positions it reports are O(h) quantized (or O(h²)
only on average, erratic in h).  The structure theorem says where the atoms are: for a contact
piece [x0, x1] (first and last window start in contact) with L = x1 − x0 and P = ⌈L⌉, on the
two lattices X_i = x0 + i and Y_i = x1 − i (i = 0 … P − 1); a single contact point is one atom
at x0.  A piece's atoms are fixed by two numbers.

What.  :func:`fit` takes a solution on the uniform shift-closed mesh (the discovery solve) and
identifies its pieces and their lattices.  The fitted mesh (:func:`rodopt.mesh.lattice_mesh`) is
made of shift chains r + j·w only (so every window pair is exact): the end chains (residues 0 and
T mod w), one chain per lattice (residue x0 mod w, x1 mod w), and between each two of these on the
circle [0, w) evenly spaced chains at about the nominal h.  Lattice nodes are never added beside
uniform ones (that splits an atom between a node and its near twin); the neighbouring chains
move with the lattice instead.  The unknowns are then u, one force per lattice atom (the chain
windows are the active set, as equalities B = 0) and the lattice offsets; besides the KKT
equations of
"min F_h subject to B = 0 on the chain windows", each chain has one equation of its own,

    Σ_i f_i · (u(s_i + w) − u(s_i)) = 0         (s_i the chain's atoms, w the window),

the discrete form of B'(s) = u(s + w) − u(s) = 0 at the atoms (the continuum's B' vanishes on the
contact set; for P1 elements on a chain node this derivative is exact).  It is the window part of
the Lagrangian's derivative in the offset at fixed (u, f).  Measured on the simple model against
its exact solution (T = 6.1 and 7.3, chains moved by d around the exact x0): the root of this
equation is 2.3e-5, 5.7e-6, 1.4e-6 off at 25 … 200 per turn (order 2.0); the full envelope
derivative (the energy's dependence on the moved cells included: the maximum of the
equality-constrained energy in the offset) puts it 1.3e-3, 4.4e-4, 4.3e-5 off (T = 6.1) and
9.5e-3 … 6.7e-5 (T = 7.3), because the energy also measures how well the moved cells interpolate
u; a centred difference of B beside the atom, 5e-4 … 5e-5.  The equations are solved by Newton in
the offsets (finite-difference Jacobian, one sparse KKT solve per evaluation).

The fitted point is not the minimizer of the discrete inequality problem on the moved mesh: the
windows between the atoms are left free, and the certificate reports how far they dip below zero
(``violation``, O(h³) on the simple model) and the smallest atom weight (``min_weight``; negative
means the structure guessed is not the solution's, e.g. past an event).  Between the continuum's
structure changes the fitted point depends smoothly on T and on the model's parameters as long as
the division of the arcs is kept (``counts``; a chain of fits in T keeps it until a cell leaves
[h/1.5, 1.5 h], then re-divides: a jump of a few per cent of the O(h²) error, measured on the
simple model in T ∈ [6, 6.2], against jumps of the whole O(h²) error at every step on the uniform
mesh), so the events of a sweep are located on it (:mod:`rodopt.sweep`).

Scope: Problem (A) with ``>=`` windows, no box bounds active, no length or shortening constraint,
pieces whose lattices do not share a chain (a piece with L within a cell of an integer is
near a change of P: ``fit`` refuses it and says so).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .analysis import measure
from .kkt import energy_derivatives
from .mesh import lattice_arcs, lattice_mesh, primitive, window_matrix
from .solution import Result, Solution
from .transcribe import Problem

__all__ = ["FittedPiece", "Fitted", "FitError", "fit", "fit_pieces", "fit_event", "pieces_of"]

#: Newton steps on the offsets, and on the KKT system of one offset vector (non-quadratic energies).
MAX_OFFSET_STEPS, MAX_KKT_STEPS = 25, 80

#: Finite-difference step of the offsets' Jacobian, in units of the window.
FD_STEP = 1e-7


from .errors import FitError  # noqa: E402  (rodopt.errors; importable here as before)


@dataclass(frozen=True)
class FittedPiece:
    """One contact piece on the fitted mesh.

    Attributes
    ----------
    x0, x1 : float
        First and last atom (window starts; equal for a single contact point).
    P : int
        Atoms per lattice (⌈x1 − x0⌉; 1 for a point).
    atoms : ndarray (n, 2)
        (position, weight) of its atoms in increasing x: X_i = x0 + i and Y_i = x1 − i.
    kind : {'point', 'interval'}
    """

    x0: float
    x1: float
    P: int
    atoms: np.ndarray
    kind: str

    @property
    def L(self) -> float:
        """Length x1 − x0 of the contact set (0 for a point)."""
        return self.x1 - self.x0

    @property
    def p(self) -> float:
        """L − (P − 1) ∈ (0, 1] (the theorem's p; 0 for a point)."""
        return self.L - (self.P - 1) if self.kind == "interval" else 0.0


@dataclass(frozen=True)
class Fitted:
    """A solution on the structure-fitted mesh (:func:`fit`).

    Attributes
    ----------
    solution : Solution
        u, ζ, B and the window forces on the fitted mesh (``method='fitted'``).
    problem : Problem
        The problem on the fitted mesh.
    pieces : list of FittedPiece
    atoms : ndarray (n, 2)
        All atoms (position, weight), increasing x.
    energy : float
        F_h on the fitted mesh.
    violation : float
        max(0, −min B) over all windows (the windows between atoms are not imposed).
    min_weight : float
        Smallest atom weight (< 0: the structure is not the solution's).
    residual : dict
        Infinity norms: ``stationarity`` (per unit length), ``windows`` (the chain windows' B),
        ``offsets`` (the chains' own equations).
    offset_steps, kkt_solves : int
    seconds : float
        Wall time of the fit (the discovery solve not included).
    counts : tuple
        (circular order of the chains, cells per arc) of the fitted mesh: pass it to the next
        :func:`fit_pieces` of a chain in T.
    remeshed : bool
        The counts given could not be kept (a lattice passed an end chain): the mesh was re-divided.
    jacobian : ndarray or None
        The last Jacobian of the offsets' equations (pass it to the next fit of a chain).
    """

    solution: Solution
    problem: Problem
    pieces: list
    atoms: np.ndarray
    energy: float
    violation: float
    min_weight: float
    residual: dict = field(default_factory=dict)
    offset_steps: int = 0
    kkt_solves: int = 0
    seconds: float = 0.0
    counts: tuple = ()
    remeshed: bool = False
    jacobian: np.ndarray | None = None

    @property
    def T(self) -> float:
        return self.problem.mesh.T

    def structure(self) -> list[tuple[str, int]]:
        """(kind, P) of each piece: what changes at an event."""
        return [(pc.kind, pc.P) for pc in self.pieces]


# ---- the mesh ----------------------------------------------------------------------

def _circ(a, b, w):
    """Signed circular difference a − b in [−w/2, w/2)."""
    return np.mod(np.asarray(a) - b + 0.5 * w, w) - 0.5 * w


def _order(T: float, theta: np.ndarray, w: float) -> tuple:
    """The circular order of the special residues (0, T mod w, the lattices): fixed while the counts are."""
    t = np.mod(T, w)
    ends = [0.0] if min(t, w - t) < 1e-12 * w else [0.0, t]
    special = np.concatenate([ends, np.mod(theta, w)])
    return tuple(np.argsort(special, kind="stable"))


# ---- pieces from a discovery solve -------------------------------------------------

@dataclass(frozen=True)
class _Layout:
    """Unknown offsets θ and how the atoms of each piece hang on them."""

    kinds: list        # per piece: 'point' or 'interval'
    P: list            # per piece
    slots: list        # per piece: (index of x0 in θ, index of x1 in θ or None)


def pieces_of(solution: Solution, problem: Problem) -> list[tuple[float, float, int, str]]:
    """(x0, x1, P, kind) of each contact piece of a uniform-mesh solution (its analysis' pieces)."""
    an = measure(problem, solution)
    h, w = problem.mesh.h, problem.mesh.window
    out = []
    for pc in an.pieces:
        L = pc.x1 - pc.x0
        if L <= 1.5 * h:
            out.append((0.5 * (pc.x0 + pc.x1), 0.5 * (pc.x0 + pc.x1), 1, "point"))
            continue
        near = abs(L / w - round(L / w)) * w
        if near < 1.5 * h and round(L / w) > 0:
            raise FitError(f"the contact piece [{pc.x0:.6g}, {pc.x1:.6g}] has length {L:.6g}, within "
                           f"{near:.2g} of a multiple of the window: it is at a change of P, where the "
                           f"two lattices share a chain")
        out.append((pc.x0, pc.x1, int(math.ceil(L / w)), "interval"))
    return out


def _nudged(theta: np.ndarray, T: float, w: float, h: float) -> np.ndarray:
    """A guess with no lattice on another chain (there it could not move): off by 0.05 h if so."""
    theta = np.asarray(theta, float).copy()
    for _ in range(4):
        t = np.mod(theta, w)
        others = np.concatenate([[0.0, np.mod(T, w)], t])
        d = np.abs(_circ(t[:, None], others[None, :], w))
        d[np.arange(t.size), 2 + np.arange(t.size)] = np.inf
        near = d.min(axis=1) < 0.01 * h
        if not near.any():
            break
        theta[near] += 0.037 * h          # (not a multiple of the 0.05 h by which T may be nudged)
    return theta


def _layout(pieces) -> tuple[_Layout, np.ndarray]:
    theta, kinds, P, slots = [], [], [], []
    for x0, x1, p, kind in pieces:
        kinds.append(kind)
        P.append(int(p))
        if kind in ("point", "integer"):
            slots.append((len(theta), None))
            theta.append(x0)
        else:
            slots.append((len(theta), len(theta) + 1))
            theta += [x0, x1]
    return _Layout(kinds, P, slots), np.array(theta, float)


def _atom_starts(layout: _Layout, theta: np.ndarray, w: float):
    """Per atom: (position, index in θ of its lattice, piece)."""
    pos, lat, piece = [], [], []
    for k, (kind, P, (a, b)) in enumerate(zip(layout.kinds, layout.P, layout.slots)):
        if kind == "point":
            pos.append(theta[a]); lat.append(a); piece.append(k)
            continue
        if kind == "integer":               # L = P exactly: one lattice, P + 1 atoms
            for i in range(P + 1):
                pos.append(theta[a] + i * w); lat.append(a); piece.append(k)
            continue
        for i in range(P):
            pos.append(theta[a] + i * w); lat.append(a); piece.append(k)
            pos.append(theta[b] - i * w); lat.append(b); piece.append(k)
    pos = np.array(pos)
    o = np.argsort(pos, kind="stable")
    return pos[o], np.array(lat)[o], np.array(piece)[o]


# ---- the fitted system -------------------------------------------------------------

class _System:
    """Evaluate the fitted system at offsets θ: KKT solve on the moved mesh, then the chains' equations."""

    def __init__(self, problem: Problem, layout: _Layout, theta0: np.ndarray, u0_x: np.ndarray,
                 u0: np.ndarray, tol: float, counts: tuple | None = None, event: str | None = None):
        self.problem, self.layout, self.tol, self.event = problem, layout, tol, event
        self.base = problem.mesh
        self.w = self.base.window
        T, n = self.base.T, self.base.per_turn
        gap = _min_gap(T, theta0, self.w)
        if gap < 1e-6 * self.base.h:
            raise FitError(f"a lattice coincides with another chain (residues {gap:.2g} apart): "
                           f"the fitted mesh would have a cell of length 0")
        self.theta0 = theta0
        self.order = _order(T, theta0, self.w)
        # the previous fit's counts while the chains keep their circular order (no node appears
        # or vanishes along a chain of fits), else new ones
        given = counts is not None and tuple(counts[0]) == self.order
        if given:
            # ... and while every cell stays within a factor 1.5 of h (an arc that grew by a
            # cell gets a new division: a jump of the solution of a few per cent of its O(h²) error)
            arcs = lattice_arcs(T, theta0, self.w)[1]
            m = np.asarray(counts[1], float)
            cell = arcs / m if arcs.size == m.size else np.array([np.inf])
            given = bool(np.all(cell <= 1.5 * self.base.h) and np.all((m == 1) | (cell >= self.base.h / 1.5)))
        _, c = lattice_mesh(T, n, theta0, self.w, tuple(counts[1]) if given else None)
        self.counts = (self.order, c)
        self.remeshed = counts is not None and not given
        self.u_start = (u0_x, u0)
        self.f_start = None
        self.pos_start = None
        self.kkt_solves = 0
        self.quadratic = bool(getattr(problem.model, "quadratic", False))
        self.jacobian = None

    def remesh(self, theta, T):
        """New circular order and division of the arcs (a lattice passed another chain)."""
        self.order = _order(T, theta, self.w)
        self.counts = (self.order, lattice_mesh(T, self.base.per_turn, theta, self.w)[1])
        self.remeshed = True

    def distorted(self, z) -> bool:
        """Whether the kept division leaves a cell outside [h/1.5, 1.5 h] at z."""
        theta, T = self.split(z)
        arcs = lattice_arcs(T, theta, self.w)[1]
        m = np.asarray(self.counts[1], float)
        if arcs.size != m.size:
            return True
        cell = arcs / m
        h = self.base.h
        return not bool(np.all(cell <= 1.5 * h) and np.all((m == 1) | (cell >= h / 1.5)))

    def split(self, z):
        """(offsets, T) of an unknown vector z (T its last entry when an event is located)."""
        z = np.asarray(z, float)
        return (z[:-1], float(z[-1])) if self.event else (z, self.base.T)

    def evaluate(self, z, u=None, f=None, x_prev=None):
        theta, T = self.split(z)
        if _order(T, theta, self.w) != self.order:
            raise FitError("a lattice passed another chain (an end chain or another lattice) while fitting")
        mesh, _ = lattice_mesh(T, self.base.per_turn, theta, self.w, self.counts[1])
        prob = replace(self.problem, mesh=mesh)
        pos, lat, piece = _atom_starts(self.layout, theta, self.w)
        starts = mesh.x[mesh.pairs[:, 0]]
        idx = np.searchsorted(starts, pos - 1e-9 * self.w)
        idx = np.minimum(idx, len(starts) - 1)
        bad = np.abs(starts[idx] - pos) > 1e-9 * self.w
        if np.any(bad):
            raise FitError(f"an atom at {pos[bad][0]:.6g} has no window on the fitted mesh (it is past the "
                           f"last window start {starts[-1]:.6g})")
        if np.unique(idx).size != idx.size:
            raise FitError("two atoms on one window: the lattices of a piece coincide (a change of P)")
        if u is None:
            if self.pos_start is not None and self.pos_start.size == pos.size:
                u = _mapped_by_lattice(self.u_start[1], self.u_start[0], self.pos_start, mesh.x, pos)
            else:
                u = _mapped(self.u_start[1], self.u_start[0], mesh.x)
            f = self.f_start
        elif x_prev is not None and (x_prev.size != mesh.n or T != x_prev[-1]):
            u = _mapped(u, x_prev, mesh.x)
        u, f, e = self._kkt(prob, u, idx, f)
        pairs = mesh.pairs[idx]
        du = u[pairs[:, 1]] - u[pairs[:, 0]]
        if self.event is None:
            # each lattice: its atoms' B' weighted by their forces (the window part of ∂L/∂offset)
            r = np.zeros(theta.size)
            norm = np.zeros(theta.size)
            np.add.at(r, lat, f * du)
            np.add.at(norm, lat, np.abs(f))
            r = r / np.maximum(norm, 1e-300)
        elif self.event == "p_change":
            # L = P exactly (one lattice of P + 1 atoms): B' = 0 at the first and at the last atom
            r = np.array([du[0], du[-1]])
        elif self.event == "onset":          # a contact point of weight 0, B' = 0 there
            r = np.array([du[0], f[0]])
        else:                                # "split": a contact point with B' = B'' = 0 there
            r = np.array([du[0], window_curvature(mesh.x, u, pairs[0])])
        return dict(z=np.asarray(z, float).copy(), theta=theta.copy(), T=T, mesh=mesh, problem=prob, u=u, f=f,
                    idx=idx, pos=pos, lat=lat, piece=piece, r=r, energy=e)

    def _kkt(self, prob, u, idx, f):
        mesh = prob.mesh
        W = window_matrix(mesh.x, mesh.pairs[idx]).tocsr()
        Wf = W[:, 1:-1]
        N = mesh.n
        f = np.zeros(idx.size) if f is None or f.size != idx.size else f.copy()
        u = u.copy()
        u[0], u[-1] = prob.u_left, prob.u_right          # the ends are data (the guess may come from another T)
        scale = self.base.h
        step = np.inf
        for it in range(MAX_KKT_STEPS):
            if it == 1 and self.quadratic:
                break                        # one Newton step solves a quadratic energy's KKT system
            e, g, H = energy_derivatives(prob, u)
            r1 = g[1:-1] - Wf.T @ f
            r2 = W @ u
            size = 1.0 + np.abs(u).max() + np.abs(f).max(initial=0)
            res = max(np.abs(r1).max(initial=0) / scale, np.abs(r2).max(initial=0))
            if it > 0 and (res < self.tol * size or step < 1e-12 * size):
                break
            K = sp.bmat([[H[1:-1, 1:-1], -Wf.T], [-Wf, None]], format="csc")
            self.kkt_solves += 1
            try:
                d = spla.splu(K).solve(np.concatenate([-r1, r2]))
            except RuntimeError as exc:
                raise FitError(f"the fitted KKT matrix is singular ({exc})") from None
            if not np.all(np.isfinite(d)):
                raise FitError("the fitted KKT solve returned non-finite values")
            alpha = 1.0
            if not self.quadratic:
                # damped: halve the step while the KKT residual grows (a guess from another T
                # can be far for a nonconvex energy)
                res0 = max(np.abs(r1).max(initial=0) / scale, np.abs(r2).max(initial=0))
                for _ in range(8):
                    u_t = u.copy()
                    u_t[1:-1] += alpha * d[: N - 2]
                    f_t = f + alpha * d[N - 2:]
                    _, g_t, _ = energy_derivatives(prob, u_t)
                    res_t = max(np.abs(g_t[1:-1] - Wf.T @ f_t).max(initial=0) / scale, np.abs(W @ u_t).max(initial=0))
                    if np.isfinite(res_t) and res_t < res0:
                        break
                    alpha *= 0.5
            u[1:-1] += alpha * d[: N - 2]
            f = f + alpha * d[N - 2:]
            step = float(alpha * np.abs(d).max())
        else:
            raise FitError(f"Newton on the fitted KKT system did not converge in {MAX_KKT_STEPS} steps")
        return u, f, e


def _mapped(u: np.ndarray, x_old: np.ndarray, x: np.ndarray) -> np.ndarray:
    """u from the nodes x_old onto x (another T): each half measured from its own end, so the
    boundary layers stay at the ends."""
    T_old, T = float(x_old[-1]), float(x[-1])
    left = np.interp(np.minimum(x, 0.5 * T_old), x_old, u)
    right = np.interp(T_old - (T - np.maximum(x, T - 0.5 * T_old)), x_old, u)
    return np.where(x <= 0.5 * T, left, right)


def _mapped_by_lattice(u: np.ndarray, x_old: np.ndarray, pos_old: np.ndarray, x: np.ndarray,
                       pos: np.ndarray) -> np.ndarray:
    """u from x_old onto x by the piecewise-linear map that takes the old atoms (and their window
    ends, s + w) onto the new ones and the ends onto the ends: the structure moves with its lattices."""
    T_old, T = float(x_old[-1]), float(x[-1])
    a = np.concatenate([[0.0], pos_old, pos_old + 1.0, [T_old]])
    b = np.concatenate([[0.0], pos, pos + 1.0, [T]])
    o = np.argsort(a, kind="stable")
    a, b = a[o], b[o]
    keep = (a >= 0) & (a <= T_old) & (b >= 0) & (b <= T)
    a, b = a[keep], b[keep]
    if not (np.all(np.diff(a) > 0) and np.all(np.diff(b) > 0)):
        return _mapped(u, x_old, x)
    return np.interp(np.interp(x, b, a), x_old, u)


def window_curvature(x: np.ndarray, u: np.ndarray, pair) -> float:
    """B''(s+) = u'(s + w) − u'(s) at a window (s, s + w), each u' the second-order one-sided
    difference over the two cells after the node (equal cells: both arcs are divided evenly;
    the cells after s and after s + w have the same lengths on a shift-closed mesh)."""
    def d(i):
        h1, h2 = x[i + 1] - x[i], x[i + 2] - x[i + 1]
        # derivative at x[i] of the parabola through the three nodes
        return (-(2 * h1 + h2) / (h1 * (h1 + h2)) * u[i] + (h1 + h2) / (h1 * h2) * u[i + 1]
                - h1 / (h2 * (h1 + h2)) * u[i + 2])
    i, j = int(pair[0]), int(pair[1])
    if j + 2 >= x.size:
        raise FitError("the contact point is within two cells of the end of the window range")
    return d(j) - d(i)


def _solve_offsets(system: _System, z: np.ndarray, tol: float, jacobian: np.ndarray | None = None):
    """Newton on the chains' equations r(z) = 0: a finite-difference Jacobian, or a given one
    (the previous fit's) updated by Broyden while the residual falls by half a step."""
    cur = system.evaluate(z)
    steps = 0
    J = None if jacobian is None or np.shape(jacobian) != (cur["z"].size,) * 2 else np.array(jacobian, float)
    last = np.inf
    redivided = 0
    for steps in range(1, MAX_OFFSET_STEPS + 1):
        res = float(np.abs(cur["r"]).max(initial=0))
        if res < tol and redivided < 3 and system.distorted(cur["z"]):
            # converged on arcs stretched beyond [h/1.5, 1.5 h] on the way (an event's T far from
            # its guess): divide them anew and converge again
            system.remesh(*system.split(cur["z"]))
            cur = system.evaluate(cur["z"], cur["u"], cur["f"], cur["mesh"].x)
            redivided += 1
            res = float(np.abs(cur["r"]).max(initial=0))
        if res < tol:
            system.jacobian = J
            return cur, steps - 1
        n = cur["z"].size
        if J is None or res > 0.5 * last:
            J = np.empty((n, n))
            for k in range(n):
                t = cur["z"].copy()
                t[k] += FD_STEP * system.w
                J[:, k] = (system.evaluate(t, cur["u"], cur["f"], cur["mesh"].x)["r"] - cur["r"]) / (FD_STEP * system.w)
        last = res
        try:
            step = -np.linalg.solve(J, cur["r"])
        except np.linalg.LinAlgError:
            raise FitError("the offsets' Jacobian is singular") from None
        # a full step unless it makes a lattice pass another chain (or T mod w pass a lattice):
        # then halve it
        # at most 3 cells for a lattice (the previous u is a good start for the next KKT solve
        # only nearby: a nonconvex energy's Newton wanders from far), a tenth of a window for T
        lim = np.full(step.size, 3 * system.base.h)
        if system.event:
            lim[-1] = 0.1 * system.w
        scale_down = float(np.min(lim / np.maximum(np.abs(step), 1e-300)))
        if scale_down < 1:
            step *= scale_down
        for _ in range(20):
            nxt = cur["z"] + step
            theta, T = system.split(nxt)
            if _min_gap(T, theta, system.w) > 0.01 * system.base.h:
                break
            step *= 0.5
        else:
            raise FitError("no Newton step on the offsets keeps the lattices off the other chains")
        if _order(T, theta, system.w) != system.order:
            system.remesh(theta, T)          # a lattice passed a chain: divide the arcs anew
        new = system.evaluate(nxt, cur["u"], cur["f"], cur["mesh"].x)
        s = new["z"] - cur["z"]
        ss = float(s @ s)
        if ss > 0 and np.isfinite(ss):      # (a step of 0 would put 0/0 into every entry of J)
            J = J + np.outer(new["r"] - cur["r"] - J @ s, s) / ss      # Broyden's update
        cur = new
    if np.abs(cur["r"]).max(initial=0) < tol:
        system.jacobian = J
        return cur, steps
    raise FitError(f"the offsets did not converge in {MAX_OFFSET_STEPS} Newton steps "
                   f"(residual {np.abs(cur['r']).max():.3g})")


def _min_gap(T: float, theta: np.ndarray, w: float) -> float:
    """Smallest circular distance from a lattice's residue to any other special residue."""
    t = np.mod(theta, w)
    others = np.concatenate([[0.0, np.mod(T, w)], t])
    d = np.abs(_circ(t[:, None], others[None, :], w))
    d[np.arange(t.size), 2 + np.arange(t.size)] = np.inf
    return float(d.min()) if d.size else np.inf


def fit_pieces(problem: Problem, pieces, u_guess: tuple[np.ndarray, np.ndarray], *, tol: float = 1e-11,
               counts: tuple | None = None, jacobian: np.ndarray | None = None) -> Fitted:
    """The fitted solution of `problem` for a given structure, from a guess.

    Parameters
    ----------
    problem : Problem
        On the uniform shift-closed mesh (the chains to move are chosen on it).
    pieces : list of (x0, x1, P, kind)
        The structure and first guesses of its lattices (``kind`` 'point' or 'interval';
        for a point x1 = x0 and P = 1).
    u_guess : (x, u), (x, u, f) or (x, u, f, positions)
        A guess of u, mapped onto the fitted mesh (each half from its own end), optionally of
        the atoms' forces in increasing x (a previous fit's ``atoms[:, 1]``) and of their
        positions (``atoms[:, 0]``): u is then mapped piecewise linearly with the atoms (and
        the ends of their windows), as the structure moves.
    tol : float
        On the KKT residuals and on the chains' equations.
    counts : tuple, optional
        ``Fitted.counts`` of the previous fit of a chain in T: its cells per arc of the fitted
        mesh (:func:`rodopt.mesh.lattice_mesh`) are kept while the chains keep their circular
        order, so that no node appears or vanishes (``Fitted.remeshed`` says when they could not be).
    jacobian : ndarray, optional
        ``Fitted.jacobian`` of the previous fit of a chain (Newton updates it by Broyden).

    Returns
    -------
    Fitted

    Raises
    ------
    FitError
        When the structure cannot be fitted here (lattices sharing a chain, an atom past the
        window range, no convergence); the message says which.
    """
    t0 = time.perf_counter()
    _check_scope(problem)
    layout, theta = _layout(pieces)
    theta = _nudged(theta, problem.mesh.T, problem.mesh.window, problem.mesh.h)
    system = _System(problem, layout, theta, np.asarray(u_guess[0], float), np.asarray(u_guess[1], float), tol,
                     counts)
    if len(u_guess) > 2 and u_guess[2] is not None:
        system.f_start = np.asarray(u_guess[2], float)       # the atoms' forces, in increasing x
    if len(u_guess) > 3 and u_guess[3] is not None:
        system.pos_start = np.asarray(u_guess[3], float)     # and their positions: u is mapped with them
    cur, steps = _solve_offsets(system, theta, tol, jacobian)
    return _record(system, cur, steps, time.perf_counter() - t0)


def fit_event(problem: Problem, event: str, x0: float, P: int, T: float, u_guess: tuple[np.ndarray, np.ndarray], *,
              tol: float = 1e-11, jacobian: np.ndarray | None = None) -> Fitted:
    """The T of a structure change of the continuum, solved for on the fitted system itself.

    At a change of P of a contact interval (``event='p_change'``) the length x1 − x0 is the
    integer P: the two lattices are one, x0 + i (i = 0 … P), and both ends of the contact set
    have B' = 0; at the onset of contact (``'onset'``) the single contact point has weight 0
    and B' = 0; where a contact point becomes an interval (``'split'``) the point has
    B' = 0 and B'' = 0 (B'' by second-order one-sided differences of u at s and s + w).
    Either way T is one more unknown and the system stays square: two equations, (x0, T)
    unknown, the KKT system inside (:func:`fit_pieces`).  No trial
    solves and no bracket: the discretization's own event, O(h²) from the continuum's.

    Parameters
    ----------
    problem : Problem
        Any problem of the family (its model, ends and window; its mesh gives per_turn).
    event : {'p_change', 'onset', 'split'}
    x0, P, T : float, int, float
        Guesses of the first atom and of T; P the integer length at a change of P (1 at an onset).
    u_guess : (x, u) or (x, u, f)
        A guess of u (and of the event's atoms' forces, in increasing x).
    jacobian : ndarray, optional
        ``Fitted.jacobian`` of a nearby event (the previous change of P of a chain): Newton starts
        with it and updates it (Broyden) instead of differencing.

    Returns
    -------
    Fitted
        At the event: ``Fitted.T`` is its T; one piece, kind ``'integer'`` (P + 1 atoms) or
        ``'point'`` (weight 0).
    """
    from .mesh import make_mesh
    if event not in ("p_change", "onset", "split"):
        raise ValueError(f"fit_event: event must be 'p_change', 'onset' or 'split', got {event!r}")
    t0 = time.perf_counter()
    _check_scope(problem)
    w, h = problem.mesh.window, problem.mesh.h
    if min(T % w, w - T % w) < 0.01 * h:
        T += 0.05 * h                     # T on a multiple of the window: the end chains would merge
    prob = replace(problem, mesh=make_mesh(T, problem.mesh.per_turn, problem.mesh.window))
    kind = "integer" if event == "p_change" else "point"
    layout, theta = _layout([(x0, x0 + P * problem.mesh.window if kind == "integer" else x0,
                              int(P) if event == "p_change" else 1, kind)])
    theta = _nudged(theta, T, prob.mesh.window, prob.mesh.h)
    system = _System(prob, layout, theta, np.asarray(u_guess[0], float), np.asarray(u_guess[1], float), tol,
                     event=event)
    if len(u_guess) > 2 and u_guess[2] is not None:
        system.f_start = np.asarray(u_guess[2], float)       # the event's atoms' forces, increasing x
    cur, steps = _solve_offsets(system, np.concatenate([theta, [T]]), tol, jacobian)
    return _record(system, cur, steps, time.perf_counter() - t0)


def fit(solution: Solution, problem: Problem, *, tol: float = 1e-11) -> Fitted:
    """Refit a uniform-mesh solution on the structure-fitted mesh.

    The pieces and lattices come from the solution's analysis (its polished atoms); the
    fitted mesh is built through the lattices (:func:`rodopt.mesh.lattice_mesh`) and the
    offsets solve their own equations (module docstring).  Cost: a few sparse KKT solves (one per
    evaluation; a quadratic energy takes one Newton step each).

    Parameters
    ----------
    solution : Solution
        A solution of Problem (A) on its uniform shift-closed mesh.
    problem : Problem
        Its problem (:func:`rodopt.fit` rebuilds it from ``solution.config`` when not given).
    tol : float

    Returns
    -------
    Fitted

    Raises
    ------
    FitError
        When it does not apply (no contact, a piece at a change of P, a constraint other
        than the windows); the message says why.

    Examples
    --------
    >>> import rodopt
    >>> p = rodopt.Problem(rodopt.make_model("simple"), rodopt.make_mesh(6.1, 50))
    >>> fd = rodopt.fit(rodopt.solve(p), p)
    >>> [(pc.kind, pc.P) for pc in fd.pieces], round(fd.pieces[0].x0, 4)
    ([('interval', 3)], 1.282)
    """
    _check_scope(problem)
    if not solution.success:
        raise FitError(f"the discovery solve was not successful ({solution.status})")
    pieces = pieces_of(solution, problem)
    if not pieces:
        raise FitError("the solution has no contact: there is nothing to fit")
    return fit_pieces(problem, pieces, (solution.x, solution.u), tol=tol)


def _check_scope(problem: Problem) -> None:
    if problem.kind != ">=":
        raise FitError("the fitted discretization needs the window constraint B(u) >= 0")
    others = [c.name for c in problem.constraints if c.name != "windows"]
    if others:
        raise FitError(f"the fitted discretization handles the windows alone, not {others}")
    if problem.symmetric:
        raise FitError("the fitted discretization solves the full problem: drop solver.symmetric")


def _record(system: _System, cur: dict, steps: int, seconds: float) -> Fitted:
    prob, mesh, u, f = cur["problem"], cur["mesh"], cur["u"], cur["f"]
    pairs = mesh.pairs
    f_all = np.zeros(len(pairs))
    f_all[cur["idx"]] = f
    zeta = primitive(mesh.x, u)
    B = zeta[pairs[:, 1]] - zeta[pairs[:, 0]]
    e, g, _ = energy_derivatives(prob, u)
    W = window_matrix(mesh.x, pairs[cur["idx"]]).tocsr()
    stat = np.abs(g[1:-1] - W[:, 1:-1].T @ f).max() / mesh.h
    layout = system.layout
    pieces = []
    for k, (kind, P, (a, b)) in enumerate(zip(layout.kinds, layout.P, layout.slots)):
        sel = cur["piece"] == k
        at = np.stack([cur["pos"][sel], f[sel]], 1)
        x0 = float(cur["theta"][a])
        x1 = x0 + P * system.w if kind == "integer" else x0 if b is None else float(cur["theta"][b])
        pieces.append(FittedPiece(x0, x1, P, at, kind))
    atoms = np.stack([cur["pos"], f], 1)
    sol = Solution(x=mesh.x, u=u, zeta=zeta, window_start=mesh.x[pairs[:, 0]], window_end=mesh.x[pairs[:, 1]],
                   B=B, force=f_all, energy=float(e), result=Result.SUCCESS, status="Fitted_Succeeded",
                   iterations=system.kkt_solves, build_seconds=0.0, solve_seconds=seconds, tol=system.tol,
                   per_turn=mesh.per_turn, method="fitted")
    residual = {"stationarity": float(stat), "windows": float(np.abs(B[cur["idx"]]).max()),
                "offsets": float(np.abs(cur["r"]).max(initial=0))}
    return Fitted(solution=sol, problem=prob, pieces=pieces, atoms=atoms, energy=float(e),
                  violation=float(max(0.0, -B.min())), min_weight=float(f.min()), residual=residual,
                  offset_steps=steps, kkt_solves=system.kkt_solves, seconds=seconds, counts=system.counts,
                  remeshed=system.remeshed, jacobian=system.jacobian)


def solution_mesh(solution: Solution, base) -> "Mesh | None":
    """The structure-fitted mesh a solution lives on, from its own nodes and windows, or None.

    A point of a continuation in T on the fitted system (:func:`rodopt.fitted_continuation.continue_in_T`)
    lives on a :func:`~rodopt.mesh.lattice_mesh`, not on the uniform mesh its config builds; its
    file stores how to build that mesh again, and :func:`rodopt.io.load_point` checks the nodes
    against it.  This gives the :class:`~rodopt.mesh.Mesh` of such a solution to analyse it on:
    its nodes, with its windows as the pairs, when they make a shift-closed mesh of the domain
    and window of `base` (the config's mesh): nodes from 0 to T, every window exact (it starts
    and ends on nodes, of the window's length up to rounding), and every node with a node one
    window to its right starting a window.  Anything else: None.
    """
    from .mesh import Mesh
    x = np.asarray(solution.x, float)
    T, w = float(base.T), float(base.window)
    scale = 1e-9 * max(1.0, T)
    if x.size < 2 or x[0] != 0 or abs(x[-1] - T) > scale or not np.all(np.diff(x) > 0):
        return None
    a, b = np.asarray(solution.window_start, float), np.asarray(solution.window_end, float)
    i = np.clip(np.searchsorted(x, a), 0, x.size - 1)
    j = np.clip(np.searchsorted(x, b), 0, x.size - 1)
    if a.size == 0 or not (np.all(x[i] == a) and np.all(x[j] == b)) or np.abs(b - a - w).max() > scale:
        return None
    # shift-closed: a node x_k ≤ T − w has its partner x_k + w, and starts one window exactly
    k = np.flatnonzero(x <= T - w + scale)
    partner = np.clip(np.searchsorted(x, x[k] + w - scale), 0, x.size - 1)
    if not np.all(np.abs(x[partner] - x[k] - w) <= scale) or not np.array_equal(np.sort(i), k):
        return None
    pairs = np.stack([i, j], 1).astype(np.int64)
    return Mesh(x=x, pairs=pairs, T=float(x[-1]), window=w, h=base.h, per_turn=base.per_turn)
