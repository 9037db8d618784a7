"""Strict JSON (auv_marl.jsonio): NaN as null, infinities as "inf" / "-inf", numpy
values as numbers; every JSON file the CLI and the training scripts write parses with
a parser that refuses NaN and Infinity."""

import json
import math

import numpy as np
import pytest

from auv_marl import jsonio


def _strict(text: str):
    def refuse(constant):
        raise AssertionError(f"{constant} in a JSON file")

    return json.loads(text, parse_constant=refuse)


def test_non_finite_numbers_and_numpy_values_by_hand():
    value = {
        "nan": math.nan, "inf": math.inf, "ninf": -np.float64("inf"), "f32": np.float32(0.5),
        "i64": np.int64(3), "array": np.array([1.0, np.nan]), "tuple": (1, math.inf),
        "nested": [{"x": np.nan}], 4: "int key",
    }  # fmt: skip
    text = jsonio.dumps(value)
    assert _strict(text) == {
        "nan": None, "inf": "inf", "ninf": "-inf", "f32": 0.5, "i64": 3,
        "array": [1.0, None], "tuple": [1, "inf"], "nested": [{"x": None}], "4": "int key",
    }  # fmt: skip
    back = jsonio.loads(text)
    assert back["inf"] == math.inf and back["ninf"] == -math.inf and back["nan"] is None
    assert back["tuple"] == [1, math.inf]


def test_loads_refuses_what_is_not_strict_unless_asked():
    with pytest.raises(ValueError, match="not strict JSON: NaN"):
        jsonio.loads('{"x": NaN}')
    assert math.isinf(jsonio.loads('{"x": Infinity}', strict=False)["x"])
    with pytest.raises(TypeError):
        jsonio.dumps({"x": object()})
