"""Property-based test (hypothesis) of the env's inputs on every backend: reset seeds and options
(layouts, instructions, unknown keys) and actions, drawn from valid and invalid values.

Each call either works, and then the env uses exactly what it was given (the layout and the
instruction as given, the action clipped as documented), or raises ValueError (or gymnasium's
own error) with a message that names the bad value. Never anything else.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings  # the dev extra (pyproject.toml)
from hypothesis import strategies as st

from backends.registry import available_backends
from ifig_bench.env import ENV_ID, RESET_OPTIONS
from tasks import spec
from tasks.instructions import instruction_set
from tasks.layout import Layout, sample_layout

TASKS = ("single", "multi")
#: Errors the env may raise for bad input: ValueError and gymnasium's own (a negative seed).
ALLOWED = (ValueError, gym.error.Error)
#: Text that is never an instruction (no letters of any token).
NOT_WORDS = "xyz0123 ,.-_"

# -- what is drawn: (kind, value, fragments) ---------------------------------------------------
# kind "valid": must work; "bad": must raise, naming one of the fragments; "maybe": may work or
# raise (a layout moved at random may break the layout rules, a given instruction may be
# infeasible for a given layout), naming one of the fragments if it raises.


def _layout_dict(task: str, seed: int) -> dict:
    return sample_layout(task, np.random.default_rng(seed)).to_dict()


def layouts(task: str):
    names = spec.get_task(task).state_names
    other = TASKS[1 - TASKS.index(task)]
    seeds = st.integers(0, 2**32 - 1)
    not_xy = st.one_of(st.text(max_size=4), st.none(), st.dictionaries(st.text(max_size=2), st.integers(), max_size=1),
                       st.lists(st.floats(), max_size=4).filter(
                           lambda v: not (len(v) == 2 and all(math.isfinite(x) for x in v))))

    def bad_xy(seed, name, value):
        layout = _layout_dict(task, seed)
        layout[name] = value
        return "bad", layout, [f"layout[{name!r}] = {value!r}"]

    def wrong_keys(seed, drop, extra):
        layout = _layout_dict(task, seed)
        changed = []
        if drop is not None:
            del layout[drop]
            changed.append(drop)
        if extra is not None:
            layout[extra] = [0.0, 0.6]
            changed.append(extra)
        return "bad", layout, [repr(k) for k in changed] or ["layout keys"]

    def moved(seed, name, dx, dy):
        layout = _layout_dict(task, seed)
        layout[name] = [layout[name][0] + dx, layout[name][1] + dy]
        return "maybe", layout, ["invalid layout", "no instruction"]

    return st.one_of(
        st.just(("valid", None, [])),
        st.builds(lambda s: ("maybe", _layout_dict(task, s), ["no instruction"]), seeds),
        st.builds(lambda s: ("maybe", sample_layout(task, np.random.default_rng(s)), ["no instruction"]), seeds),
        st.builds(lambda s: ("bad", sample_layout(other, np.random.default_rng(s)), [repr(other)]), seeds),
        st.one_of(st.text(max_size=6), st.integers(), st.floats(), st.lists(st.sampled_from(names), max_size=3))
        .map(lambda v: ("bad", v, [repr(v)])),
        st.builds(wrong_keys, seeds, st.one_of(st.none(), st.sampled_from(names)),
                  st.one_of(st.none(), st.text(max_size=4).filter(lambda k: k not in names), st.integers()))
        .filter(lambda case: case[2] != ["layout keys"]),
        st.builds(bad_xy, seeds, st.sampled_from(names), not_xy),
        st.builds(moved, seeds, st.sampled_from(names), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
    )


def instructions(task: str):
    known = instruction_set(task)
    valid = st.sampled_from(known).flatmap(lambda i: st.sampled_from(
        [i, i.text, i.text.lower(), f"  {i.text.title()} ", tuple(i.text.split()), list(i.text.lower().split())])
        .map(lambda v: ("valid", v, [i.text])))
    invalid = st.one_of(st.text(alphabet=NOT_WORDS, max_size=12), st.integers(), st.floats(),
                        st.lists(st.text(alphabet=NOT_WORDS, max_size=4), max_size=4),
                        st.lists(st.sampled_from(known).map(lambda i: i.text), min_size=2, max_size=2))
    return st.one_of(st.just(("valid", None, [])), valid, invalid.map(lambda v: ("bad", v, [repr(v)])))


def resets(task: str):
    """(seed, options, cases, instruction text the env must then use or None) of one reset."""
    seed = st.one_of(st.none(), st.integers(0, 2**31 - 1).map(lambda s: ("valid", s, [])),
                     st.integers(-1000, -1).map(lambda s: ("bad", s, [str(s)])))

    def combine(seed_case, layout_case, instruction_case, extra_key):
        seed_case = seed_case or ("valid", None, [])
        options, cases = {}, [seed_case]
        if layout_case[1] is not None:
            options["layout"] = layout_case[1]
            cases.append(layout_case)
        if instruction_case[1] is not None:
            options["instruction"] = instruction_case[1]
            given = instruction_case[2]
            # a given instruction may be infeasible for a given layout
            cases.append(("maybe", None, given) if instruction_case[0] == "valid" and "layout" in options
                         else instruction_case)
        if extra_key is not None:
            options[extra_key] = 1
            cases.append(("bad", extra_key, [repr(extra_key)]))
        instruction = instruction_case[2][0] if instruction_case[0] == "valid" and instruction_case[2] else None
        return seed_case[1], options or None, cases, instruction

    not_options = st.one_of(st.text(max_size=6), st.integers(), st.lists(st.integers(), max_size=2))
    return st.one_of(
        st.builds(combine, seed, layouts(task), instructions(task),
                  st.one_of(st.none(), st.text(max_size=5).filter(lambda k: k not in RESET_OPTIONS), st.integers())),
        st.builds(lambda s, o: (s[1] if s else None, o, [s or ("valid", None, []), ("bad", o, [repr(o)])], None),
                  seed, not_options),
    )


def actions():
    finite = st.floats(-3, 3, allow_nan=False)
    valid = st.one_of(st.lists(finite, min_size=2, max_size=2),
                      st.tuples(finite, finite).map(lambda t: np.array(t, np.float32)))
    wrong_shape = st.one_of(st.lists(finite, max_size=4).filter(lambda v: len(v) != 2),
                            st.lists(finite, min_size=2, max_size=2).map(lambda v: [v]))
    not_finite = st.tuples(st.sampled_from([math.nan, math.inf, -math.inf]), finite, st.booleans()).map(
        lambda t: [t[0], t[1]] if t[2] else [t[1], t[0]])
    not_numbers = st.one_of(st.text(max_size=5), st.none(), st.booleans(),
                            st.dictionaries(st.text(max_size=2), st.integers(), max_size=1),
                            st.lists(st.text(max_size=3), min_size=2, max_size=2),
                            st.lists(st.booleans(), min_size=2, max_size=2))
    return st.one_of(
        valid.map(lambda a: ("valid", a, [])),
        wrong_shape.map(lambda a: ("bad", a, [f"shape {np.asarray(a).shape}"])),
        not_finite.map(lambda a: ("bad", a, ["not finite"])),
        not_numbers.map(lambda a: ("bad", a, [f"action {a!r} is not numbers"])),
    )


# -- the property ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def envs():
    made: dict = {}

    def get(backend: str, task: str):
        if (backend, task) not in made:
            made[backend, task] = gym.make(ENV_ID, task=task, backend=backend, include_image=False)
        return made[backend, task]

    yield get
    for env in made.values():
        env.close()


def _outcome(call, cases):
    """Run ``call``; check it against what the drawn cases allow. True if it worked."""
    must_fail = any(kind == "bad" for kind, _, _ in cases)
    fragments = [f for kind, _, names in cases if kind in ("bad", "maybe") for f in names]
    try:
        result = call()
    except ALLOWED as exc:
        message = str(exc)
        assert fragments, f"a valid input was refused: {type(exc).__name__}: {message}"
        assert any(f in message for f in fragments), f"{message!r} names none of {fragments}"
        return None
    assert not must_fail, f"accepted bad input {[(k, v) for k, v, _ in cases if k == 'bad']}"
    return result


@pytest.mark.parametrize("backend", available_backends())
@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(data=st.data())
def test_every_input_works_as_given_or_is_refused_by_name(envs, backend, data):
    task = data.draw(st.sampled_from(TASKS), label="task")
    env = envs(backend, task)
    seed, options, cases, instruction = data.draw(resets(task), label="reset")
    reset = _outcome(lambda: env.reset(seed=seed, options=options), cases)
    if reset is None:
        return
    observation, info = reset
    assert env.observation_space.contains(observation)
    given_layout = (options or {}).get("layout")
    if given_layout is not None:  # the layout as given, not a changed one
        expected = given_layout.to_dict() if isinstance(given_layout, Layout) else given_layout
        assert env.unwrapped.layout.to_dict() == {k: [float(v) for v in xy] for k, xy in expected.items()}
    if instruction is not None:  # the instruction as given (in canonical form)
        assert info["instruction"] == instruction

    for _ in range(data.draw(st.integers(0, 3), label="steps")):
        kind, action, names = data.draw(actions(), label="action")
        before = env.unwrapped.command
        step = _outcome(lambda: env.step(action), [(kind, action, names)])
        if step is None:
            assert np.array_equal(env.unwrapped.command, before), "a refused action moved the hand"
            continue
        observation, _, terminated, truncated, _ = step
        expected = spec.HAND_WORKSPACE.clip(before + spec.ACTION_SCALE * np.clip(np.asarray(action, float), -1, 1))
        assert np.allclose(env.unwrapped.command, expected), "the action was changed beyond the documented clipping"
        assert env.observation_space.contains(observation)
        if terminated or truncated:
            break
