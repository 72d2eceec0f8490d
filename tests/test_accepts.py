"""Capabilities are stated once (``accepts``): every refusal is derived from it and reported with its reason."""

import pytest

import rodopt
from rodopt import Config, Direct, Exact, Length, Problem, SolverOptions, SolvePath, Windows, make_mesh, make_model
from rodopt.build import check_continuation_key, check_continuation_keys2
from rodopt.config import ConfigError
from rodopt.continuation import DomainFamily, family_refusal
from rodopt.continuation.families import Family, IntegralFamily
from rodopt.corrector import Corrector, FromCoarse, default_method, not_from_coarse
from rodopt.methods import Method

SIMPLE = make_model("simple")


def _p(T=6.0, n=40, **kw):
    return Problem(SIMPLE, make_mesh(T, n), **kw)


def test_the_corrector_s_fallback_carries_the_refusal_of_its_accepts():
    plain = _p()
    long = _p(constraints=(Windows(), Length(40.0)))
    assert Corrector(None).accepts(plain) is None and Method().accepts(long) is None
    why = Corrector(None).accepts(long)
    assert why is not None and "no other constraint" in why and "length" in why
    prev = Direct().solve(_p(6.0, constraints=(Windows(), Length(40.0))), SolverOptions())
    sol = Corrector(prev).solve(_p(6.1, constraints=(Windows(), Length(40.6))), SolverOptions())
    assert sol.success and sol.path is SolvePath.CORRECTOR_IPOPT and sol.declined == {"corrector": why}
    # a step the corrector takes declines nothing
    ok = Corrector(Direct().solve(plain, SolverOptions())).solve(_p(6.1), SolverOptions())
    assert ok.path is SolvePath.CORRECTOR and ok.declined == {}


def test_the_reason_is_kept_in_the_files(tmp_path):
    prev = Direct().solve(_p(6.0, constraints=(Windows(), Length(40.0))), SolverOptions())
    sol = Corrector(prev).solve(_p(6.1, constraints=(Windows(), Length(40.6))), SolverOptions())
    back = rodopt.load(rodopt.save(sol, tmp_path / "s.nc"))
    assert back.declined == sol.declined and back.declined["corrector"].startswith("the corrector handles")


def test_the_default_cold_path_is_chosen_by_the_same_statement():
    quadratic = _p(6.0, 100)
    assert not_from_coarse(quadratic) is None and isinstance(default_method(quadratic), FromCoarse)
    for p, word in ((_p(6.0, 100, bounds=(-2.0, 5.0)), "box bounds"),
                    (Problem(make_model("rod", {"r": 2.0, "alpha": 0.5}), make_mesh(6.0, 100)), "convex quadratic"),
                    (_p(6.0, 40), "twice as fine")):
        why = not_from_coarse(p)
        assert why is not None and word in why and isinstance(default_method(p), Direct)
    # capability and preference differ: FromCoarse takes the rod (it is only not the faster path there)
    rod = Problem(make_model("rod", {"r": 2.0, "alpha": 0.5}), make_mesh(6.0, 100))
    assert FromCoarse().accepts(rod) is None


def test_a_method_that_refuses_raises_its_reason():
    p = Problem(make_model("rod", {"r": 2.0, "alpha": 0.5}), make_mesh(3.0, 20))
    why = Exact().accepts(p)
    assert why is not None and Exact().accepts(_p()) is None
    with pytest.raises(ValueError) as exc:
        Exact().solve(p)
    assert str(exc.value) == f"solver.method: {why}"


def test_each_continuation_family_says_what_it_refuses():
    plain, eq = _p(3.0, 20), _p(3.0, 20, constraints=(Windows("="),))
    long = _p(3.0, 20, constraints=(Windows(), Length(20.0)))
    boxed = _p(3.0, 20, bounds=(-2.0, 2.0))
    assert Family.accepts(plain) is None and DomainFamily.accepts(plain) is None and Family.accepts(eq) is None
    assert "equality windows" in DomainFamily.accepts(eq)
    assert IntegralFamily.accepts(long) is None and "two parameters" in Family.accepts(long)
    assert "domain.T" in DomainFamily.accepts(long) and "constraint.length" in DomainFamily.accepts(long)
    assert all("solver.bounds" in f.accepts(boxed) for f in (Family, DomainFamily))
    assert "solver.bounds" in IntegralFamily.accepts(_p(3.0, 20, bounds=(-2.0, 2.0), constraints=long.constraints))
    # the constructors refuse with the same words
    with pytest.raises(ValueError) as exc:
        DomainFamily(eq)
    assert str(exc.value) == DomainFamily.accepts(eq)
    # family_refusal picks the family continuation would use
    assert family_refusal(long) is None and family_refusal(long, in_T=True) == DomainFamily.accepts(long)
    assert family_refusal(long, two_parameter=True) == Family.accepts(long)


@pytest.mark.parametrize("data, key, in_T", [
    ({"solver": {"bounds": [-2, 2]}}, "model.params.k", False),
    ({"solver": {"symmetric": True}}, "domain.u_left", False),
    ({"constraint": {"thickness": 0.1}}, "model.params.k", False),
    ({"constraint": {"kind": "="}}, "domain.T", True),
    ({"constraint": {"length": 20}}, "domain.T", True),
])
def test_the_configuration_check_reports_the_family_s_reason(data, key, in_T):
    base = {"model": {"name": "custom", "params": {"k": 1}, "a": "1/2", "b": "k*(u+1)^2/2"},
            "domain": {"T": 3}, "mesh": {"per_turn": 10}}
    cfg = Config.from_dict({**base, **data})
    why = family_refusal(rodopt.build_problem(cfg), in_T=in_T)
    assert why is not None
    with pytest.raises(ConfigError) as exc:
        check_continuation_key(cfg, key)
    assert str(exc.value) == f"{why} (--param {key})"


def test_two_parameters_refuse_a_length_through_the_plain_family():
    cfg = Config.from_dict({"domain": {"T": 3}, "mesh": {"per_turn": 10}, "constraint": {"length": 20}})
    with pytest.raises(ConfigError, match="two parameters") as exc:
        check_continuation_keys2(cfg, "domain.u_left", "domain.u_right")
    assert "constraint.length (got 20)" in str(exc.value)


def test_a_sweep_reports_the_corrector_s_refusal_once(tmp_path):
    lines = []
    spec = {"domain": {"T": 3}, "mesh": {"per_turn": 20}, "constraint": {"length": 21},
            "sweep": {"T": [3.0, 3.1, 3.2]}}
    from rodopt.sweep import run_sweep
    rows = run_sweep(spec, tmp_path / "s", log=lines.append, events=False)
    assert all(r["success"] for r in rows) and [r["warm"] for r in rows] == [False, True, True]
    said = [s for s in lines if "corrector not used" in s]
    assert len(said) == 1 and said[0].startswith("sweep: corrector not used at 2 point(s): the corrector handles")


def test_one_step_control_and_one_newton_record_for_branches_and_curves():
    from dataclasses import asdict
    from rodopt.continuation import ContinuationOptions, NewtonOptions, StepControl
    from rodopt.twoparam import CurveOptions
    for o in (ContinuationOptions(ds=0.1, ds_max=0.3), CurveOptions(ds=0.02, min_cos=0.95)):
        st, nw = o.step, o.newton
        assert type(st) is StepControl and type(nw) is NewtonOptions
        assert (st.ds, st.ds_min, st.ds_max, st.grow, st.fast, st.min_cos) == \
            (o.ds, o.ds_min, o.ds_max, o.grow, o.fast, o.min_cos)
        assert (nw.max_iter, nw.tol, nw.fd_step) == (o.max_newton, o.newton_tol, o.fd_step)
        # grows after a quick corrector, up to ds_max; kept after a slow one
        assert st.after(st.ds_max / st.grow * 0.9, st.fast) == pytest.approx(st.ds_max * 0.9)
        assert st.after(st.ds_max, st.fast) == st.ds_max and st.after(st.ds, st.fast + 1) == st.ds
        assert st.turned(st.min_cos - 1e-3) and not st.turned(st.min_cos + 1e-3)
        assert st.exhausted(st.ds_min * 0.5) and not st.exhausted(st.ds_min)
        assert nw.converged(nw.tol * 0.5, 0.0) and not nw.converged(nw.tol * 2, 1.0) and nw.converged(nw.tol * 5, 10.0)
        # the options stay flat (run keys and journals write them field by field)
        assert "step" not in asdict(o) and "ds" in asdict(o)
