"""The journal: accepted points on disk (resume), halves from other processes."""

from __future__ import annotations

import numpy as np

from .records import BranchState, Event, Located, Stability
from .step import Continuer, Pt


# ---- the journal: accepted points on disk (resume), halves from other processes ------------

def encode_point(c: Continuer, p: Pt, kind: str, sp_: Located | None = None, state: dict | None = None):
    """(meta, arrays) that restore an accepted point exactly (:func:`decode_point`): z, the active set, the
    tangent, arclength, Newton iterations, F_h and ∇F_h, the stability, its special point, and the
    loop's state when it is the last point stored.  The Hessian is recomputed from z where it is
    read again (bit for bit the same)."""
    st = p.stab if p.stab is not None else c.analyse(p)
    meta = {"kind": kind, "s": float(p.s), "its": int(p.its), "energy": float(p.e),
            "stability": {"morse_index": int(st.morse_index), "face_index": int(st.face_index),
                          "cone_min": float(st.cone_min), "cone_exact": bool(st.cone_exact),
                          "n_strong": int(st.n_strong), "n_weak": int(st.n_weak), "stable": bool(st.stable),
                          "morse_exact": bool(st.morse_exact)}}
    arrays = {"z": p.z, "A": np.asarray(p.A, np.int64), "g": p.g, "eigenvalues": st.eigenvalues,
              "face_eigenvalues": st.face_eigenvalues}
    if p.t is not None:
        arrays["t"] = p.t
    if sp_ is not None:
        meta["special"] = {"type": sp_.type, "error": float(sp_.error), "detail": sp_.detail,
                           "symmetry": sp_.symmetry, "space": sp_.space,
                           "eigenvalue": None if sp_.eigenvalue is None else float(sp_.eigenvalue),
                           "windows": [int(w) for w in sp_.windows],
                           "bracket": [float(b) for b in sp_.bracket], "passage": sp_.passage}
        if sp_.event is not None:
            meta["special"]["event"] = sp_.event.to_dict()
        for name in ("mode", "old_tangent", "new_A"):
            if getattr(sp_, name) is not None:
                arrays[name] = np.asarray(getattr(sp_, name))
    if state is not None:
        meta["state"] = state
    if c.family_key(p) is not None:         # in T: the cell of the mesh z is on
        meta["family"] = c.family_key(p)
    return meta, arrays


def decode_point(c: Continuer, meta: dict, arrays: dict, full: bool = False):
    """(point, kind, special or None, loop state or None) of :func:`encode_point`'s record.

    The Hessian is evaluated again for a special point (a switch starts from it) and with `full`
    (the point a half goes on from); elsewhere it is None: a stored point is only recorded, which
    takes F_h and ∇F_h (an evaluation per point was 2 ms of the 5 ms of reading one back)."""
    z = np.asarray(arrays["z"], float)
    A = np.asarray(arrays["A"], np.int64)
    fam = c.family_for(meta.get("family"))
    v, f, lam = z[:fam.n], z[fam.n:fam.n + len(A)], float(z[-1])
    if full or "special" in meta:
        _, e, g, H, u = fam.residual(v, f, lam, A)
    else:
        e, g, H, u = float(meta["energy"]), np.asarray(arrays["g"], float), None, fam.full_u(v, lam)
    p = Pt(z, A, e, g, H, u, its=int(meta["its"]), t=arrays.get("t"), s=float(meta["s"]), fam=fam)
    st = meta["stability"]
    p.stab = Stability(eigenvalues=np.asarray(arrays["eigenvalues"], float), morse_index=st["morse_index"],
                       face_eigenvalues=np.asarray(arrays["face_eigenvalues"], float), face_index=st["face_index"],
                       cone_min=st["cone_min"], cone_exact=st["cone_exact"], n_strong=st["n_strong"],
                       n_weak=st["n_weak"], stable=st["stable"], morse_exact=st["morse_exact"])
    sp_ = None
    if "special" in meta:
        m = meta["special"]
        sp_ = Located(m["type"], p, m["error"], detail=m["detail"], symmetry=m["symmetry"],
                       eigenvalue=m["eigenvalue"], space=m["space"], mode=arrays.get("mode"),
                       windows=tuple(m["windows"]), old_tangent=arrays.get("old_tangent"),
                       new_A=None if arrays.get("new_A") is None else np.asarray(arrays["new_A"], np.int64),
                       bracket=tuple(m.get("bracket", ())), passage=m.get("passage", ""),
                       event=Event.from_dict(m["event"]) if m.get("event") else None)
    return p, meta["kind"], sp_, meta.get("state")


def assemble(records: list) -> tuple[list, list]:
    """(points, specials) in :func:`follow`'s form from decoded records, in their order."""
    pts, specials = [], []
    for p, kind, sp_, _ in records:
        if sp_ is not None:
            specials.append(sp_)
        pts.append((p, kind, len(specials) - 1 if sp_ is not None else None))
    return pts, specials


class Half:
    """One half (direction) of a branch in the journal (a :class:`rodopt.io.ProgressFolder`): point n
    of :func:`follow`'s list stored as the loop reaches it, and an end record once the half ended
    (or did not start: a one-sided switch).

    Loading keeps the points up to the last one that carries the loop's state; those of an
    iteration cut short are removed and that iteration is done again, as is everything from a
    file that cannot be read on (its writer never renamed it, or it was damaged since).  After
    loading, `done` is (points, specials, reason) for an ended half or False for one that did
    not start, `resume` the walk's :class:`~rodopt.continuation.records.BranchState` for an unfinished one; both None when
    nothing is stored.
    """

    def __init__(self, store, name: str, journal: "Journal | None" = None):
        self.store, self.name, self.journal = store, name, journal
        self.saved = 0
        self.done = None
        self.resume = None

    def load(self, c: Continuer) -> "Half":
        st, name = self.store, self.name
        end = st.read_end(name)
        if end is not None and end.get("started") is False:
            self.done = False
            return self
        raw = []
        for n in range(st.points(name)):
            try:
                raw.append(st.read_point(name, n))
            except ValueError:
                break
        complete = end is not None and isinstance(end.get("points"), int) and 0 < end["points"] <= len(raw)
        n = end["points"] if complete else 1 + max((k for k, (m, _) in enumerate(raw) if "state" in m), default=-1)
        if not complete:
            st.remove_end(name)
        st.truncate(name, n)             # beyond what is kept: redone, and must not be read later
        if n == 0:
            return self
        records = [decode_point(c, m, a, full=not complete and k == n - 1) for k, (m, a) in enumerate(raw[:n])]
        pts, specials = assemble(records)
        if complete:
            self.done = (pts, specials, str(end.get("reason", "")))
        else:
            state = records[-1][3]
            p0 = pts[-1][0]
            p0.stab = None          # recomputed with its spectra, which the next step reads
            self.resume = BranchState.from_json(state, pts, specials)
        self.saved = n
        if self.journal is not None:
            self.journal.restored += n
        return self

    def save(self, c: Continuer, pts: list, specials: list, state: dict | None = None) -> None:
        """Store the points after those stored; `state` (the loop's, at the last point) goes with the last."""
        for n in range(self.saved, len(pts)):
            p, kind, si = pts[n]
            self.store.write_point(self.name, n, *encode_point(c, p, kind, specials[si] if si is not None else None,
                                                          state if n == len(pts) - 1 else None))
            self.saved = n + 1

    def finish(self, c: Continuer, pts: list, specials: list, reason: str) -> None:
        self.save(c, pts, specials)
        self.store.write_end(self.name, {"reason": reason, "points": len(pts)})

    def unstarted(self) -> None:
        self.store.write_end(self.name, {"started": False, "points": 0})


class Journal:
    """:func:`follow_branch`'s `journal` (a :class:`rodopt.io.ProgressFolder`, which does the file
    work): one :class:`Half` per half of a branch, ``0+``/``0-`` for the start's, ``s<k>+``/``s<k>-``
    for the switch at special point k."""

    def __init__(self, store):
        self.store = store
        self.restored = 0           # points read back rather than solved

    def half(self, name: str, c: Continuer) -> Half:
        return Half(self.store, name, self).load(c)

    def ended(self, name: str) -> bool:
        """Whether both halves of `name` ended (read back, nothing to solve)."""
        return all(self.store.ended(f"{name}{s}") for s in "+-")


def half_name(name: str, sign: int) -> str:
    return f"{name}{'+' if sign > 0 else '-'}"


def decode_half(c: Continuer, data: tuple) -> tuple:
    """(points, specials, reason) of a half a worker followed (:func:`switch_task`), counted as followed."""
    records, reason = data
    pts, specials = assemble([decode_point(c, m, a) for m, a in records])
    c.done[0] += len(pts)
    for s in specials:
        c.done[1][s.type] = c.done[1].get(s.type, 0) + 1
    return pts, specials, reason
