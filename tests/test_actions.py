"""Actions are real numbers on every face: bool, str, bytes, complex and object actions are
refused with the dtype named (they were coerced: True became full thrust, "0.3" was
parsed, the imaginary part dropped); any float or int dtype, arrays or lists, is taken."""

import numpy as np
import pytest

import auv_marl
from auv_marl import ActionError
from auv_marl.actions import real_array
from auv_marl.vector import VectorAUVEnv
from auv_marl.wrappers import CBFShield

BAD = {
    "bool": np.ones(5, dtype=bool),
    "str": np.array(["0.3"] * 5),
    "bytes": np.array([b"0.3"] * 5),
    "complex": np.full(5, 0.3 + 1j),
    "object": np.array([0.3] * 5, dtype=object),
    "python bools": [True] * 5,
    "a string": "0.3 0.3 0.3 0.3 0.3",
}
GOOD = {
    "float32": np.full(5, 0.3, dtype=np.float32),
    "float64": np.full(5, 0.3),
    "float16": np.full(5, 0.3, dtype=np.float16),
    "int8": np.zeros(5, dtype=np.int8),
    "uint16": np.ones(5, dtype=np.uint16),
    "a list of floats": [0.3] * 5,
    "a tuple of ints": (0, 1, 0, -1, 0),
}


def _actions(env, value):
    actions = {a: np.zeros(5, dtype=np.float32) for a in env.agents}
    actions["auv_2"] = value
    return actions


@pytest.mark.parametrize("name", list(BAD))
@pytest.mark.parametrize("face", ["parallel", "shielded", "wrapper", "aec"])
def test_non_real_actions_are_refused_with_their_dtype_on_every_dict_face(face, name):
    if face == "aec":
        env = auv_marl.env("consensus_rl")
        env.reset(seed=0)
        for agent in env.agent_iter():
            if agent == "auv_2":
                with pytest.raises(ActionError, match="action of auv_2"):
                    env.step(BAD[name])
                    env.step(np.zeros(5))  # the physics steps once the last agent acts
                    env.step(np.zeros(5))
                    env.step(np.zeros(5))
                return
            env.step(np.zeros(5, dtype=np.float32))
    env = auv_marl.parallel_env("consensus_rl", shield=face == "shielded")
    if face == "wrapper":
        env = CBFShield(env)
    env.reset(seed=0)
    before = env.unwrapped.snapshot().states.copy()
    with pytest.raises(ActionError, match=r"action of auv_2 (has dtype|is not an array)"):
        env.step(_actions(env, BAD[name]))
    np.testing.assert_array_equal(env.unwrapped.snapshot().states, before)  # nothing moved


@pytest.mark.parametrize("name", list(GOOD))
def test_every_real_dtype_and_plain_sequences_are_taken_alike(name):
    runs = []
    for value in (GOOD[name], np.asarray(GOOD[name], dtype=np.float64)):
        env = auv_marl.parallel_env("consensus_rl")
        env.reset(seed=0)
        env.step(_actions(env, value))
        runs.append(env.unwrapped.snapshot().states.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("name", ["bool", "str", "complex", "object"])
def test_the_vector_faces_refuse_them_too(name):
    config = auv_marl.scenarios.make("consensus_rl")
    vector = VectorAUVEnv(config, 2)
    vector.reset([0, 1])
    bad = np.broadcast_to(BAD[name], (2, 5, 5))
    with pytest.raises(ActionError, match=f"actions has dtype {bad.dtype}"):
        vector.step(bad)
    from auv_marl.training.sb3_env import AUVVecEnv

    sb3 = AUVVecEnv(config, copies=1)
    sb3.reset()
    with pytest.raises(ActionError, match="has dtype"):
        sb3.step_async(np.broadcast_to(BAD[name], (5, 5)))


def test_real_array_names_what_it_converts():
    assert real_array(np.int64(3), "x").dtype == np.float64
    with pytest.raises(ActionError, match="gain has dtype bool"):
        real_array(True, "gain")
    with pytest.raises(ActionError, match="is not an array of numbers"):
        real_array([[1.0, 2.0], [3.0]], "ragged")
