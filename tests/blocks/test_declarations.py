"""dcukf.declare (Param, check_params, Registry) and the registries built on it in blocks (estimator kinds,
process-model kinds): validation messages name the key and what is valid; registration is checked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators import (
    FilterNode,
    estimator_kind,
    estimator_kinds,
    register_estimator,
    unregister_estimator,
)
from dcukf.blocks.models import ModelInputs, build_process_model, process_model_kinds
from dcukf.declare import REQUIRED, Param, ParamError, Registry, check_params


def test_number_ranges_types_and_infinity():
    p = Param("theta", "number", REQUIRED, "attenuation", lo=0, lo_open=True, allow_inf=True)
    assert p.validate(3) == 3.0 and isinstance(p.validate(3), float) and p.validate(np.float32(2.5)) == 2.5
    assert p.validate(math.inf) == math.inf
    for bad, msg in [
        (0, "must be > 0, got 0; valid: a number > 0 (inf allowed)"),
        (-2.5, "must be > 0, got -2.5"),
        (math.nan, "got nan"),
        (True, "expected a number > 0 (inf allowed), got boolean True"),
        ("1", "got string '1'"),
        ([1.0], "got array [1.0]"),
    ]:
        with pytest.raises(ParamError) as e:
            p.validate(bad)
        assert e.value.key == "theta" and msg in e.value.detail, e.value.detail
    q = Param("p", "number", 0.5, "", lo=0, hi=1)
    assert q.valid() == "a number in [0, 1]" and q.validate(1) == 1.0
    with pytest.raises(ParamError, match=r"must be finite, got inf; valid: a number in \[0, 1\]"):
        q.validate(math.inf)


def test_integers_booleans_strings_vectors():
    r = Param("rounds", "integer", 5, "", lo=1)
    assert r.validate(np.int64(3)) == 3 and type(r.validate(np.int64(3))) is int
    with pytest.raises(ParamError, match="expected an integer, got float 3.0"):
        r.validate(3.0)
    b = Param("diagnostics", "boolean", True)
    assert b.validate(np.bool_(False)) is False and b.default_text() == "true"
    with pytest.raises(ParamError, match="expected true or false, got integer 0"):
        b.validate(0)
    s = Param("mean", "string", "information", "", choices=("diffusion", "information"))
    assert s.validate("diffusion") == "diffusion" and s.default_text() == "'information'"
    with pytest.raises(
        ParamError, match="'infromation' is not valid; did you mean 'information'\\? valid: diffusion, information"
    ):
        s.validate("infromation")
    v = Param("x", "vector", None, "", derived="the mean")
    assert v.validate(None) is None and v.default_text() == "the mean"
    out = v.validate([1, 2])
    assert out.dtype == np.float64 and out.tolist() == [1.0, 2.0]
    with pytest.raises(ParamError, match="got an array of 2 dimensions"):
        v.validate([[1.0]])
    with pytest.raises(ParamError, match="got non-finite entries"):
        v.validate([1.0, math.nan])
    u = Param("w", ("string", "matrix", "table"), None, "", choices=("metropolis",))
    assert u.valid() == "'metropolis', a matrix (array of rows) or a table" and u.type_text() == "string/matrix/table"
    assert u.validate({"1": {"1": 1.0}}) == {"1": {"1": 1.0}} and u.validate([[1.0]]).shape == (1, 1)
    with pytest.raises(ValueError, match="unknown type 'float'"):
        Param("bad", "float")


def test_check_params_fills_defaults_in_order_and_names_the_key():
    params = (Param("a", "integer", 1), Param("b", "number", REQUIRED, "the b"), Param("c", "string", "x"))
    assert check_params(params, {"b": 2, "a": 3}, "toy option") == {"a": 3, "b": 2.0, "c": "x"}
    assert list(check_params(params, {"b": 2}, "toy option")) == ["a", "b", "c"]
    with pytest.raises(ParamError) as e:
        check_params(params, {"a": 3}, "toy option")
    assert e.value.key is None and "missing required toy option 'b' (the b); valid: a number" in e.value.detail
    with pytest.raises(ParamError) as e:
        check_params(params, {"b": 1, "bb": 2}, "toy option")
    assert e.value.key == "bb" and e.value.detail == "unknown toy option 'bb'; did you mean 'b'? valid: a, b, c"


def test_registry():
    r: Registry[str] = Registry("thing")
    r.add("one", "1")
    r.add("one", "1")  # the same entry again is fine
    with pytest.raises(ValueError, match="thing 'one' is registered already"):
        r.add("one", "other")
    r.add("one", "other", replace=True)
    assert r.get("one") == "other" and r.kinds() == ("one",) and "one" in r and len(r) == 1
    with pytest.raises(ParamError, match="unknown thing 'on'; did you mean 'one'\\? valid: one"):
        r.get("on")
    assert r.remove("one") == "other" and r.kinds() == ()


def test_estimator_registration_is_checked_and_reversible():
    with pytest.raises(BlockError, match="option names must be unique and not \\['rule'\\]"):
        register_estimator("toy_bad", params=(Param("rule", "string", "x"),))(type("T", (FilterNode,), {}))
    with pytest.raises(BlockError, match="estimator kind 'isolated' is registered already"):
        register_estimator("isolated")(type("T", (FilterNode,), {"__doc__": "Another."}))
    assert estimator_kind("isolated").cls.__name__ == "IsolatedNode"

    @register_estimator("toy_copy", summary="a toy", fuses=False)
    class Toy(FilterNode):
        pass

    try:
        e = estimator_kind("toy_copy")
        assert (
            Toy.kind == "toy_copy"
            and e.summary == "a toy"
            and [p.name for p in e.params] == ["rule", "diagnostics", "kernel"]
        )
        assert estimator_kinds()[-1] == "toy_copy"
    finally:
        unregister_estimator("toy_copy")
    assert "toy_copy" not in estimator_kinds()
    with pytest.raises(BlockError, match="unknown estimator kind 'toy_copy'"):
        estimator_kind("toy_copy")


def test_process_model_registry_builds_the_kinds():
    assert process_model_kinds()[:4] == ("twin", "linear", "fmu", "python")
    A = np.array([[0.0, 1.0], [-1.0, 0.0]])
    lin = build_process_model(
        "linear", ModelInputs(dt=0.1, Q=np.eye(2) * 1e-4, values={"A": A}, state_names=("a", "b"))
    )
    py = build_process_model(
        "python",
        ModelInputs(dt=0.1, Q=np.eye(2) * 1e-4, state_names=("a", "b"), f=lambda x, u, w, p: x @ A.T, substeps=50),
    )
    x = np.array([[1.0, 0.5]])
    np.testing.assert_allclose(py.propagate(x), lin.propagate(x), rtol=1e-9)  # RK4 vs exact ZOH
    with pytest.raises(BlockError, match="process model 'linear' needs the matrix A"):
        build_process_model("linear", ModelInputs(dt=0.1, Q=np.eye(2)))
    with pytest.raises(BlockError, match="unknown process model kind 'twn'; did you mean 'twin'"):
        build_process_model("twn", ModelInputs(dt=0.1, Q=np.eye(2)))
