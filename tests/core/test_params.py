"""Params: defaults, immutability, validation messages and warnings."""

from __future__ import annotations

import dataclasses
import math
import re
import warnings

import pytest
from conftest import one_line

from granpde import ParameterWarning, Params
from granpde.cli import main

BASE_CASE = {
    "B31": 1.0,
    "B32": 5.0,
    "k": 10.0,
    "M1": 3.0,
    "M2": -3.0,
    "Bp": -1.0,
    "Br": -10.0,
    "phi_c": 0.68,
    "S": 100.0,
    "alpha_deg": 20.0,
    "G": 2.5,
    "N": 0.4,
}


def test_defaults_are_the_figures_base_case():
    p = Params()
    assert p.as_dict() == BASE_CASE
    assert p.c_normal == 3.0
    assert set(Params.names()) == set(BASE_CASE)


def test_defaults_raise_no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Params()


def test_derived_quantities():
    p = Params(alpha_deg=30.0, G=2.0)
    assert p.alpha == pytest.approx(math.pi / 6)
    assert p.g_x == pytest.approx(1.0)
    assert p.g_y == pytest.approx(math.sqrt(3.0))
    # exactly zero at the end points, so that the symmetric / static cases are exact
    assert Params(alpha_deg=0).g_x == 0.0
    assert Params(alpha_deg=90).g_y == 0.0


def test_values_are_stored_as_floats():
    p = Params(k=1, S=200)
    assert type(p.k) is float and type(p.S) is float


def test_immutable():
    p = Params()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.N = 0.3  # type: ignore[misc]


def test_hashable_and_equal_by_value():
    assert Params() == Params()
    assert hash(Params()) == hash(Params())
    assert Params() != Params(N=0.3)


def test_replace_returns_changed_copy():
    p = Params()
    q = p.replace(N=0.3, alpha_deg=45)
    assert q.N == 0.3 and q.alpha_deg == 45.0
    assert p.N == 0.4 and p.alpha_deg == 20.0  # original untouched
    others = {k: v for k, v in q.as_dict().items() if k not in ("N", "alpha_deg")}
    assert others == {k: v for k, v in BASE_CASE.items() if k in others}


def test_replace_unknown_name_is_type_error_naming_it():
    with pytest.raises(TypeError, match="bogus"):
        Params().replace(bogus=1)


def test_replace_validates():
    with pytest.raises(ValueError, match="Br"):
        Params().replace(Br=5)


def test_unknown_keyword_in_constructor():
    with pytest.raises(TypeError):
        Params(bogus=1)  # type: ignore[call-arg]


def test_non_number_rejected():
    with pytest.raises(TypeError, match="N"):
        Params(N="0.4")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="k"):
        Params(k=True)


def test_positive_Br_error_explains_the_papers_sign():
    with pytest.raises(ValueError) as err:
        Params(Br=10)
    msg = str(err.value)
    assert "Br" in msg and "10" in msg
    assert "<= 0" in msg
    assert "'B_r = 10'" in msg and "Br = -10" in msg


def test_Br_zero_is_allowed():
    assert Params(Br=0).Br == 0.0


# (changes, parameter named, fragment of the allowed range)
BAD = [
    ({"Bp": 0.0}, "Bp", "< 0"),
    ({"Bp": 2.0}, "Bp", "< 0"),
    ({"N": 0.0}, "N", "(0, 1)"),
    ({"N": 1.0}, "N", "(0, 1)"),
    ({"N": -0.1}, "N", "(0, 1)"),
    ({"phi_c": 0.0}, "phi_c", "(0, 1)"),
    ({"phi_c": 1.2}, "phi_c", "(0, 1)"),
    ({"alpha_deg": -1.0}, "alpha_deg", "[0, 90]"),
    ({"alpha_deg": 91.0}, "alpha_deg", "[0, 90]"),
    ({"B31": -0.5}, "B31", ">= 0"),
    ({"B32": -1.0}, "B32", ">= 0"),
    ({"k": -1.0}, "k", ">= 0"),
    ({"S": 0.0}, "S", "> 0"),
    ({"S": -5.0}, "S", "> 0"),
    ({"G": 0.0}, "G", "> 0"),
    ({"G": -2.5}, "G", "> 0"),
]


@pytest.mark.parametrize(("changes", "name", "allowed"), BAD)
def test_out_of_range_message_names_parameter_value_and_range(changes, name, allowed):
    value = changes[name]
    with pytest.raises(ValueError) as err:
        Params(**changes)
    msg = str(err.value)
    assert re.search(rf"\b{name}\s*=\s*{value:g}\b", msg), msg
    assert allowed in msg, msg


def test_zero_viscosity_rejected():
    with pytest.raises(ValueError, match="B31 \\+ B32"):
        Params(B31=0, B32=0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("name", ["N", "G", "Br", "M1"])
def test_non_finite_rejected(name, bad):
    with pytest.raises(ValueError) as err:
        Params(**{name: bad})
    msg = str(err.value)
    assert name in msg and "finite" in msg


def test_warning_when_mean_at_or_above_packing():
    with pytest.warns(ParameterWarning, match="phi_c"):
        p = Params(N=0.7)
    assert p.N == 0.7  # valid, only warned
    with pytest.warns(ParameterWarning):
        Params(N=0.5, phi_c=0.5)


def test_warning_when_normal_stress_combination_negative():
    with pytest.warns(ParameterWarning, match="2 M1 \\+ M2"):
        p = Params(M1=1, M2=-3)
    assert p.c_normal == -1.0


def test_parameter_warning_is_a_user_warning():
    assert issubclass(ParameterWarning, UserWarning)


def test_repr_is_readable_and_complete():
    r = repr(Params(N=0.3))
    assert r.startswith("Params(") and r.endswith(")")
    for name in BASE_CASE:
        assert f"{name}=" in r
    assert "N=0.3" in r and "Br=-10" in r
    assert len(r) < 200


def test_from_attrs_round_trip():
    p = Params(N=0.25, alpha_deg=60, M2=10)
    attrs = dict(p.as_dict(), solver="x", tol=1e-7)
    assert Params.from_attrs(attrs) == p


def test_parameter_warning_points_at_the_callers_line():
    with pytest.warns(ParameterWarning) as caught:
        Params(N=0.7)
    assert caught[0].filename == __file__
    with pytest.warns(ParameterWarning) as caught:
        Params().replace(N=0.7)
    assert caught[0].filename == __file__


def test_infinite_normal_stress_combination_blames_M1():
    with pytest.raises(ValueError, match=r"M1=1e\+308.*2 M1 \+ M2 = inf"):
        Params(M1=1e308)


def test_numpy_zero_dimensional_arrays_are_numbers_as_the_settings_take_them():
    # Params refused np.array(2.0), which RelaxSettings(mobility=...) takes
    import numpy as np

    from granpde import RelaxSettings

    assert Params(B31=np.array(2.0), G=np.array(3)).B31 == 2.0
    assert RelaxSettings(mobility=np.array(2.0)).mobility == 2.0
    for bad in (np.array([2.0]), None, True, "2"):
        with pytest.raises(
            TypeError, match=r"^Params: B31=.* is not allowed: must be a real number"
        ):
            Params(B31=bad)


def test_a_bad_value_is_a_settings_error_like_a_bad_setting():
    from granpde import SettingsError

    with pytest.raises(SettingsError, match="parameter Br=1 is out of range"):
        Params(Br=1.0)
    with pytest.raises(SettingsError, match=r"^Params: G=inf is not allowed"):
        Params(G=math.inf)


# --- moved from test_faults.py ---
# -- 11. an infinite 2 M1 + M2 names M1 ------------------------------------------------
def test_infinite_c_normal_names_m1(capsys):
    with pytest.raises(ValueError, match=r"M1=1e\+308.*2 M1 \+ M2 = inf"):
        Params(M1=1e308)
    assert main(["steady", "--M1", "1e308"]) == 2
    line = one_line(capsys.readouterr().err, "M1")
    assert "M2=-inf" not in line and "M2 = -inf" not in line


def test_no_names_is_said_so_not_called_unknown(capsys, tmp_path):
    """``names=[]`` (or ``--names ","``) said "unknown parameter(s) []"."""
    from granpde import SettingsError

    for empty in ([], "", " , "):
        with pytest.raises(SettingsError, match="names no parameter") as info:
            Params.parse_names(empty)
        assert "unknown" not in str(info.value) and "B31" in str(info.value)
    assert main(["sensitivity", "--names", ",", "--out", str(tmp_path / "s")]) == 2
    one_line(capsys.readouterr().err, "names", "no parameter")
    with pytest.raises(SettingsError, match=r"unknown parameter\(s\) \['B3'\]"):
        Params.parse_names("B31,B3")
