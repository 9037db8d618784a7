"""Strict JSON (auv_marl.jsonio): NaN as null, infinities as "inf" / "-inf", numpy
values as numbers, by hand. (The files the CLI, the benchmark and the training scripts
write are read back with the strict loads in their own tests: test_cli, test_reproduction,
test_baselines, test_imitation, test_training.)"""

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
        "nested": [{"x": np.nan}], 4: "int key", np.int64(5): "numpy key",
    }  # fmt: skip
    text = jsonio.dumps(value)
    assert _strict(text) == {
        "nan": None, "inf": "inf", "ninf": "-inf", "f32": 0.5, "i64": 3,
        "array": [1.0, None], "tuple": [1, "inf"], "nested": [{"x": None}], "4": "int key",
        "5": "numpy key",
    }  # fmt: skip
    back = jsonio.loads(text)
    assert back["inf"] == math.inf and back["ninf"] == -math.inf and back["nan"] is None
    assert back["tuple"] == [1, math.inf]


def test_loads_refuses_what_is_not_strict_unless_asked():
    with pytest.raises(ValueError, match="not strict JSON: NaN"):
        jsonio.loads('{"x": NaN}')
    assert math.isinf(jsonio.loads('{"x": Infinity}', allow_constants=True)["x"])
    with pytest.raises(TypeError):
        jsonio.dumps({"x": object()})


def test_the_limits_said_in_the_module():
    """A text value "inf" comes back as a float unless restore_infinities=False; keys
    that json cannot write are refused, not turned into text."""
    text = jsonio.dumps({"label": "inf", "x": math.inf})
    assert jsonio.loads(text) == {"label": math.inf, "x": math.inf}
    assert jsonio.loads(text, restore_infinities=False) == {"label": "inf", "x": "inf"}
    with pytest.raises(TypeError):
        jsonio.dumps({(1, 2): 3})
