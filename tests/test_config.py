"""The TOML writer (:func:`clearance.config.dict_to_toml`): what it writes parses back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from clearance.config import dict_to_toml, tomllib
from clearance.errors import ConfigError
from clearance.fdd.params import fdd_from_table, fdd_to_toml, load_fdd
from clearance.simulation.scenario import load_scenario, parse_scenario

HOSTILE = [
    "two\nlines",
    'a "quoted" word',
    "back\\slash \\n not a newline",
    "tab\tand ' apostrophe",
    '"""triple"""',
    "unicode ϑ_det α β γ",
    "ends with a backslash \\",
    "# not a comment",
    "]\n[injected]\nkey = 1",
]


@pytest.mark.parametrize("s", HOSTILE)
def test_hostile_strings_round_trip(s):
    d = {"t": {"s": s, "list": [s, s]}}
    assert tomllib.loads(dict_to_toml(d)) == d


def test_dotted_and_quoted_keys_round_trip():
    d = {"theta_det": {"liquid-0.5": 1.25, "a.b": 2, 'quo"te': "x", "sp ace": True,
                       "": 0, "liquid-0": {"5": 3}}}
    back = tomllib.loads(dict_to_toml(d))
    assert back == d
    assert back["theta_det"]["liquid-0.5"] == 1.25  # not {'liquid-0': {'5': ...}}


def test_numpy_scalars_and_arrays():
    d = {"x": {"f": np.float64(0.5), "f32": np.float32(0.25), "i": np.int64(7),
               "i32": np.int32(-3), "b": np.bool_(True), "arr": np.array([1.5, 2.5]),
               "iarr": np.arange(3), "tuple": (np.float64(0.1), 2)}}
    text = dict_to_toml(d)
    back = tomllib.loads(text)
    assert back == {"x": {"f": 0.5, "f32": 0.25, "i": 7, "i32": -3, "b": True,
                          "arr": [1.5, 2.5], "iarr": [0, 1, 2], "tuple": [0.1, 2]}}
    assert type(back["x"]["i"]) is int and type(back["x"]["f"]) is float
    assert "np." not in text and "float64" not in text


def test_full_precision_floats():
    vals = [0.1 + 0.2, 1 / 3, 1e-300, 2.0**60 + 1.0, -0.0, 5e-324]
    back = tomllib.loads(dict_to_toml({"v": {"x": vals}}))["v"]["x"]
    assert back == vals


def test_header_with_newlines_stays_a_comment():
    text = dict_to_toml({"a": {"k": 1}}, header="line one\n[evil]\nk = 2")
    assert tomllib.loads(text) == {"a": {"k": 1}}
    assert text.startswith("# line one\n# [evil]\n# k = 2\n")


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), np.float64("-inf")])
def test_non_finite_rejected(bad):
    with pytest.raises(ConfigError, match="non-finite"):
        dict_to_toml({"a": {"k": bad}})


def test_unsupported_type_rejected():
    with pytest.raises(ConfigError, match="cannot write a object"):
        dict_to_toml({"a": {"k": object()}})


def test_fdd_and_scenario_round_trip(tmp_path):
    p = load_fdd()
    assert fdd_from_table(tomllib.loads(fdd_to_toml(p, header="h\nwith \"quotes\""))["fdd"]) == p
    s = load_scenario(Path(__file__).resolve().parents[1] / "configs" / "scenarios"
                      / "liquid-0p5hz.toml")
    assert parse_scenario(tomllib.loads(s.to_toml(header="x\ny"))) == s
