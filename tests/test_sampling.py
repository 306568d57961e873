"""Random variables and their reproducible per-index draws (cosim.studies.sampling)."""

import math

import numpy as np
import pytest
from scipy import stats

from cosim.studies import sampling
from cosim.studies.sampling import Choice, Normal, RelativeUniform, Uniform, draw, parse_variable


def test_parse_every_form():
    assert parse_variable("uniform(-0.03, 0.03)") == Uniform(-0.03, 0.03)
    assert parse_variable("normal(1, 0.5)") == Normal(1.0, 0.5)
    assert parse_variable(" normal(0, 1, low=-2, high=3) ") == Normal(0.0, 1.0, -2.0, 3.0)
    assert parse_variable("relative_uniform(0.2)") == RelativeUniform(0.2)
    assert parse_variable('choice(["linear", "modified"])') == Choice(("linear", "modified"))


@pytest.mark.parametrize("text, message", [
    ("uniform(1, 0)", "a < b"), ("uniform(0)", "takes 2"), ("gauss(0, 1)", "unknown"),
    ("normal(0, -1)", "sigma > 0"), ("normal(0, 1, lo=1)", "keywords"),
    ("normal(0, 1, low=50, high=60)", "no probability"), ("relative_uniform(1.5)", "gamma"),
    ("choice([])", "non-empty"), ("uniform(0, x)", "not a random variable"),
    ("1 + 2", "not a random variable"), ("uniform(0, inf)", "not a random variable"),
])
def test_malformed_variables_name_the_problem(text, message):
    with pytest.raises(ValueError, match=message):
        parse_variable(text)


VARIABLES = {"a": Uniform(-1.0, 2.0), "b": Normal(0.0, 1.0, low=-0.5, high=1.5),
             "c": RelativeUniform(0.1), "d": Choice((1, "x", 2.5))}


def test_a_sample_depends_on_its_index_only():
    full = draw(11, range(50), VARIABLES, {"c": 4.0})
    part = draw(11, [37, 3, 12], VARIABLES, {"c": 4.0})
    for k in VARIABLES:
        assert list(part.values[k]) == list(full.values[k][[37, 3, 12]])
    assert list(part.seeds) == list(full.seeds[[37, 3, 12]])
    other = draw(12, range(50), VARIABLES, {"c": 4.0})
    assert not np.array_equal(other.values["a"], full.values["a"])


def test_draws_follow_their_distributions():
    n = 4000
    d = draw(5, range(n), VARIABLES, {"c": 4.0})
    assert stats.kstest(d.values["a"], stats.uniform(-1.0, 3.0).cdf).pvalue > 1e-3
    trunc = stats.truncnorm(-0.5, 1.5)
    assert stats.kstest(d.values["b"], trunc.cdf).pvalue > 1e-3
    assert d.values["b"].min() >= -0.5 and d.values["b"].max() <= 1.5
    assert 3.6 <= d.values["c"].min() and d.values["c"].max() <= 4.4
    assert abs(np.mean(d.values["c"]) - 4.0) < 0.01
    counts = {v: sum(x == v for x in d.values["d"]) for v in (1, "x", 2.5)}
    assert all(abs(c / n - 1 / 3) < 0.03 for c in counts.values())
    assert {type(x) for x in d.values["d"]} == {int, str, float}


def test_noise_seeds_fit_an_fmi_integer_and_come_from_the_seed_sequence():
    seeds = sampling.noise_seeds(3, range(1000))
    assert seeds.min() >= 0 and seeds.max() <= 2**31 - 1 and len(set(seeds)) == 1000
    child = np.random.SeedSequence(3).spawn(8)[7]  # spawned per run index
    assert seeds[7] == int(child.generate_state(1, np.uint64)[0] >> np.uint64(33))


@pytest.mark.slow
def test_redrawn_samples_keep_the_others_and_meet_the_test():
    def valid(v):
        return v["a"] > 1.0  # a third of the first draws

    plain = draw(9, range(300), VARIABLES, {"c": 4.0})
    d = draw(9, range(300), VARIABLES, {"c": 4.0}, valid)
    assert np.all(d.values["a"] > 1.0)
    first = plain.values["a"] > 1.0
    assert np.all(d.attempts[first] == 0) and np.all(d.attempts[~first] > 0)
    assert np.array_equal(d.values["b"][first], plain.values["b"][first])
    # attempt k of index i: words 1 + k n ... of its SeedSequence (prefix-stable)
    i = int(np.nonzero(d.attempts == 1)[0][0])
    u = sampling.uniforms(9, [i], len(VARIABLES), attempt=1)[0]
    assert d.values["a"][i] == Uniform(-1.0, 2.0).transform(u[0])
    with pytest.raises(ValueError, match="still invalid"):
        draw(9, range(3), VARIABLES, {"c": 4.0}, lambda v: np.zeros(len(v["a"]), dtype=bool))


def test_relative_uniform_needs_a_numeric_nominal():
    with pytest.raises(ValueError, match="nominal"):
        draw(1, range(2), {"c": RelativeUniform(0.1)}, {})
    assert math.isclose(RelativeUniform(0.5).transform(np.array([1.0]), 2.0)[0], 3.0)
