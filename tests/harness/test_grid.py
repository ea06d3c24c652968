"""Grid files: parsing, validation, expansion, hashing; property tests of the parser."""

import math
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.errors import ConfigError, GridError, PluginError, RewardlabError
from bench.plan.grid import Grid, resolve_all

BASE = """
name = "t"
seed = 3
experiments = 2
trials = 2
steps = 5
[plant]
name = "arm"
[learner]
name = "fixed"
[reward]
name = "quadratic"
"""


def parse(text):
    return Grid.parse(text, "t.toml")


def test_builtin_grids_load_and_expand():
    eng = Grid.load("engel2014")
    # 200 learning trials and the greedy test trial after learning
    assert (eng.experiments, eng.trials, eng.steps) == (50, 201, 100)
    cells = resolve_all(eng)
    assert [c.document["reward"]["name"] for c in cells] == ["quadratic", "absolute", "sqrt"]
    assert len(resolve_all(Grid.load("smoke"))) == 6


def test_axes_in_file_order_and_list_values_are_values():
    g = parse(BASE + '[grid]\nreward.name = ["quadratic", "absolute"]\n'
              'reward.q = [[5.0, 0.1], [1.0, 1.0]]\n')
    cells = resolve_all(g)
    assert len(cells) == 4
    assert cells[1].document["reward"]["config"]["q"] == [1.0, 1.0]
    assert cells[2].document["reward"]["name"] == "absolute"


def test_list_parameter_outside_grid_is_not_an_axis():
    g = parse(BASE.replace('name = "quadratic"', 'name = "quadratic"\nq = [5.0, 0.1]'))
    assert len(g.cells()) == 1


def test_int_and_float_hash_equally():
    a = resolve_all(parse(BASE.replace('name = "quadratic"', 'name = "quadratic"\nq = [5, 1]')))
    b = resolve_all(parse(BASE.replace('name = "quadratic"',
                                       'name = "quadratic"\nq = [5.0, 1.0]')))
    assert a[0].key == b[0].key


def test_defaults_written_out_hash_like_omitted():
    a = resolve_all(parse(BASE))[0]
    b = resolve_all(parse(BASE.replace('name = "arm"', 'name = "arm"\nsubsteps = 10')))[0]
    assert a.key == b.key


def test_key_changes_with_parameters_and_schedule_not_with_experiments():
    k = resolve_all(parse(BASE))[0].key
    assert resolve_all(parse(BASE.replace("trials = 2", "trials = 3")))[0].key != k
    assert resolve_all(parse(BASE.replace("experiments = 2", "experiments = 9")))[0].key == k
    assert resolve_all(parse(BASE.replace('name = "arm"', 'name = "arm"\nM = 0.06')))[0].key != k


def test_key_stable_across_processes_and_hash_seeds():
    code = ("from bench.plan.grid import Grid, resolve_all; "
            "print(resolve_all(Grid.load('engel2014'))[1].key)")
    keys = set()
    for seed in ("1", "2"):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True, env={"PYTHONHASHSEED": seed, "PATH": ""})
        keys.add(out.stdout.strip())
    assert keys == {resolve_all(Grid.load("engel2014"))[1].key}


@pytest.mark.parametrize(("text", "error", "fragment"), [
    ("tirals = 3\n" + BASE, GridError, "Did you mean 'trials'"),
    (BASE.replace("experiments = 2", "experiments = 0"), GridError, "must be positive"),
    (BASE.replace("steps = 5", 'steps = "five"'), GridError, "must be an integer"),
    (BASE.replace('name = "arm"', 'name = "arn"'), PluginError, "Did you mean 'arm'"),
    (BASE.replace('name = "arm"', 'name = "arm"\nM = "heavy"'), ConfigError, "must be a number"),
    (BASE.replace('name = "arm"', 'name = "arm"\nmass = 1.0'), ConfigError, "unknown parameter"),
    (BASE.replace('name = "arm"', 'name = "arm"\nM = nan'), GridError, "not a finite number"),
    (BASE.replace('name = "arm"', 'name = "arm"\nM = inf'), GridError, "not a finite number"),
    (BASE + "[grid]\nreward.name = 'sqrt'\n", GridError, "non-empty list"),
    (BASE + "[grid]\nseed = [1, 2]\n", GridError, "section.param"),
    (BASE + "[grid]\nreward.q = []\n", GridError, "non-empty list"),
    (BASE.replace("[plant]\nname = \"arm\"\n", ""), GridError, "missing [plant]"),
    ("name = \n", GridError, "not valid TOML"),
])
def test_bad_grids_name_the_problem(text, error, fragment):
    with pytest.raises(error) as err:
        resolve_all(parse(text))
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_missing_grid_file():
    with pytest.raises(GridError, match="no grid file 'nope.toml'"):
        Grid.load("nope.toml")


# ---------------------------------------------------------------- property tests

scalars = st.one_of(st.integers(-5, 5), st.floats(allow_nan=True, allow_infinity=True),
                    st.text(max_size=5), st.booleans())
values = st.one_of(scalars, st.lists(scalars, max_size=3))
keys = st.sampled_from(["name", "seed", "experiments", "trials", "steps", "discount", "q",
                        "M", "substeps", "gain", "state", "target", "bogus", "p"])


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').encode(
            "unicode_escape").decode().replace("\\\\u", "\\u") + '"'
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


@st.composite
def grid_documents(draw):
    lines = []
    for k, v in draw(st.dictionaries(keys, values, max_size=5)).items():
        lines.append(f"{k} = {toml_value(v)}")
    for sec, plugin in (("plant", "arm"), ("learner", draw(st.sampled_from(["fixed", "random",
                                                                               "x"]))),
                        ("reward", draw(st.sampled_from(["quadratic", "sqrt", "absolute"])))):
        if draw(st.booleans()) or sec == "plant":
            lines.append(f"[{sec}]")
            lines.append(f'name = "{plugin}"')
            for k, v in draw(st.dictionaries(keys.filter(lambda k: k != "name"), values,
                                             max_size=2)).items():
                lines.append(f"{k} = {toml_value(v)}")
    if draw(st.booleans()):
        lines.append("[grid]")
        lines.append(f"reward.{draw(keys)} = {toml_value(draw(values))}")
    return "\n".join(lines) + "\n"


@settings(max_examples=300, deadline=None)
@given(grid_documents())
def test_parser_accepts_or_raises_its_own_error(text):
    try:
        cells = resolve_all(parse(text))
    except RewardlabError as err:
        assert "\n" not in str(err)
        return
    assert cells and all(len(c.key) == 16 for c in cells)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_arbitrary_text_never_crashes_the_parser(text):
    try:
        resolve_all(parse(text))
    except RewardlabError:
        pass


def test_variant_axes_apply_their_overrides_together():
    g = parse(BASE + '[grid]\nreward.name = ["quadratic", "absolute"]\n'
              'variant = [{}, { "reward.state" = "current", "plant.M" = 0.06 }]\n'
              'learner = [{ name = "fixed" }, { name = "random" }]\n')
    cells = resolve_all(g)
    assert len(cells) == 8
    c = cells[3]  # quadratic, second variant, random learner
    assert c.document["reward"]["config"]["state"] == "current"
    assert c.document["plant"]["config"]["M"] == 0.06
    assert c.document["learner"]["name"] == "random"
    assert "variant={reward.state=current, plant.M=0.06}" in c.label
    assert resolve_all(parse(BASE))[0].key == cells[0].key  # {} is the base cell


def test_bad_variant_override():
    with pytest.raises(GridError, match="must be section.param"):
        resolve_all(parse(BASE + '[grid]\nvariant = [{ "sigma" = 1.0 }]\n'))


def test_fixed_length_tuple_fields_coerce_by_position():
    from dataclasses import dataclass

    from bench import config as cfg

    @dataclass(frozen=True)
    class C:
        pair: tuple[int, float] = (1, 2.0)

    assert cfg.build(C, {"pair": [3, 4]}, "t").pair == (3, 4.0)
    with pytest.raises(ConfigError, match="must have 2 entries"):
        cfg.build(C, {"pair": [3]}, "t")
    with pytest.raises(ConfigError, match=r"pair\[0\] must be an integer"):
        cfg.build(C, {"pair": [3.5, 1]}, "t")
