"""The API checks its arguments: a TypeError or ValueError naming the function, the argument and what
it accepts, before any work (the issue's cases were AttributeErrors, a CasADi RuntimeError and an
unpack ValueError from deep inside)."""

import math

import pytest

import rodopt
from rodopt import SolverOptions, Tolerances, make_mesh, make_model
from rodopt.api import bvp_not_applicable

CFG = {"model": {"name": "simple"}, "domain": {"T": 3}, "mesh": {"per_turn": 10}}


@pytest.fixture(scope="module")
def sol():
    return rodopt.solve(CFG)


CASES = [
    # (call, exception, words the message must hold)
    (lambda s: rodopt.solve(CFG, method="direct"), TypeError,
     ["solve: method must be a Method", "rodopt.Direct()", "str 'direct'", "solver.method"]),
    (lambda s: rodopt.solve(CFG, options=dict(tol=1e-8)), TypeError,
     ["solve: options must be a SolverOptions", "got dict"]),
    (lambda s: rodopt.solve(42), TypeError, ["solve: problem must be a Problem, a Config", "got int 42"]),
    (lambda s: SolverOptions(tol=-1), ValueError, ["SolverOptions: tol must be a finite real number > 0", "-1"]),
    (lambda s: SolverOptions(tol=math.nan), ValueError, ["SolverOptions: tol", "nan"]),
    (lambda s: SolverOptions(tol="1e-8"), TypeError, ["SolverOptions: tol must be a real number", "str"]),
    (lambda s: SolverOptions(max_iter=2.5), TypeError, ["SolverOptions: max_iter must be an integer", "2.5"]),
    (lambda s: SolverOptions(max_iter=True), TypeError, ["SolverOptions: max_iter must be an integer", "bool"]),
    (lambda s: SolverOptions(ipopt=[("mu_init", 1e-6)]), TypeError, ["SolverOptions: ipopt must be a dict"]),
    (lambda s: SolverOptions(ipopt={"no_such_option": 1}), ValueError,
     ["SolverOptions.ipopt.no_such_option", "unknown IPOPT option"]),
    (lambda s: rodopt.analyze(None), TypeError, ["analyze: sol must be a Solution", "rodopt.load", "got NoneType"]),
    (lambda s: rodopt.analyze(s, problem="simple"), TypeError, ["analyze: problem must be a Problem or None"]),
    (lambda s: rodopt.analyze(s, refine="yes"), TypeError, ["analyze: refine must be True or False"]),
    (lambda s: rodopt.crosscheck({"x": 1}), TypeError, ["crosscheck: sol must be a Solution", "got dict"]),
    (lambda s: rodopt.fit(s, tol=0), ValueError, ["fit: tol must be a finite real number > 0"]),
    (lambda s: rodopt.run(CFG, "out"), TypeError, ["run: cfg must be a Config", "Config.from_dict"]),
    (lambda s: bvp_not_applicable(s), TypeError, ["bvp_not_applicable: an must be an Analysis"]),
    (lambda s: rodopt.trace_event(CFG, "onset", "model.params.alpha", "domain.T", (3, 4), range=(1, 5, 7)),
     ValueError, ["trace_event: range must be a pair (a, b)", "(1, 5, 7)"]),
    (lambda s: rodopt.trace_event(CFG, "onset", "model.params.alpha", "domain.T", 3.0, range=(1, 5)),
     TypeError, ["trace_event: range2 must be a pair of numbers", "float 3.0"]),
    (lambda s: rodopt.trace_event(CFG, "onset", "model.params.alpha", "domain.T", (3, "x"), range=(1, 5)),
     TypeError, ["trace_event: range2[1] must be a real number"]),
    (lambda s: rodopt.trace_event(CFG, 3, "model.params.alpha", "domain.T", (3, 4), range=(1, 5)),
     TypeError, ["trace_event: event must be an event name", "'onset'"]),
    (lambda s: rodopt.continue_branch(CFG, "domain.ends", 1, 0, max_branches=2.5), TypeError,
     ["continue_branch: max_branches must be an integer", "2.5"]),
    (lambda s: rodopt.continue_branch(CFG, "domain.ends", "1", 0), TypeError,
     ["continue_branch: start must be a real number", "str '1'"]),
    (lambda s: rodopt.continue_branch(CFG, "domain.ends", 1, 0, ds="big"), TypeError,
     ["continue_branch: ds must be a real number (or None)"]),
    (lambda s: rodopt.continue_branch(CFG, ("domain", "ends"), 1, 0), TypeError,
     ["continue_branch: key must be a configuration key"]),
    (lambda s: Tolerances(tol=-1e-10, h=0.1), ValueError, ["Tolerances: tol must be a finite real number ≥ 0"]),
    (lambda s: Tolerances(tol=1e-10, h=0.1, u_scale=0), ValueError, ["Tolerances: u_scale", "> 0"]),
]


@pytest.mark.parametrize("k", range(len(CASES)))
def test_a_wrong_argument_is_named_with_what_it_accepts(sol, k):
    call, exc, words = CASES[k]
    with pytest.raises(exc) as err:
        call(sol)
    for w in words:
        assert w in str(err.value), (str(err.value), w)


def test_right_arguments_still_work(sol):
    """The checks refuse only what is wrong: numpy numbers, a Problem with options, a Path."""
    import numpy as np
    opts = SolverOptions(tol=np.float64(1e-9), max_iter=np.int64(200), ipopt={"mu_init": 1e-6})
    p = rodopt.Problem(make_model("simple"), make_mesh(3.0, 10))
    s = rodopt.solve(p, rodopt.Direct(), opts)
    assert s.success and s.energy == pytest.approx(sol.energy, rel=1e-7)
    assert rodopt.solve(p, opts).success                         # options in the method's place, as documented
    an = rodopt.analyze(sol, refine=False, unconstrained=False, diagnostics=False)
    assert bvp_not_applicable(an) is None or "contact" in bvp_not_applicable(an)
    assert Tolerances(0.0, 0.0).feasibility == pytest.approx(1e-12)
