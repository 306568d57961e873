"""Random variables of uncertainty studies and their reproducible draws.

A random variable is written as a call (TOML strings in study files):

* ``uniform(a, b)``: uniform on [a, b];
* ``normal(mu, sigma)``, optionally ``normal(mu, sigma, low=A, high=B)``: the normal
  distribution, truncated to [A, B] when bounds are given;
* ``relative_uniform(gamma)``: p0 (1 + U(-gamma, gamma)) about the nominal value p0 of the key;
* ``choice([v1, v2, ...])``: one of the values, each with probability 1/n.

Draws are reproducible from one study seed s: the draws of run (sample) index i come from
``numpy.random.SeedSequence(s, spawn_key=(i,))`` (the i-th child of ``SeedSequence(s).spawn``)
alone, so they do not depend on how many runs are drawn, in which order or where.  Its
``generate_state`` 64-bit words w_0, w_1, ... give the noise seed ``w_0 >> 33`` (an integer in
[0, 2^31 - 1], the range of an FMI Integer ``seed``) and, for attempt k = 0, 1, ... of a draw of
n variables, the uniforms u_j = ((w_{1 + k n + j} >> 11) + 1/2) 2^-53 in (0, 1), j < n; each
variable maps its u_j through its inverse distribution function.  ``generate_state`` is
prefix-stable (its first m words do not depend on how many are asked for), so a redrawn sample
(attempt k > 0, for a sample rejected by a validity test) leaves the earlier words unchanged.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.special import ndtr, ndtri

#: largest noise seed (FMI Integer: 32-bit signed)
MAX_SEED = 2**31 - 1
#: attempts of a redrawn sample before giving up
MAX_ATTEMPTS = 1000


@dataclass(frozen=True)
class Uniform:
    """Uniform on [low, high]."""

    low: float
    high: float

    def transform(self, u: np.ndarray, nominal: Any = None) -> np.ndarray:
        return self.low + (self.high - self.low) * u


@dataclass(frozen=True)
class Normal:
    """Normal(mu, sigma) truncated to [low, high] (infinite bounds: not truncated)."""

    mu: float
    sigma: float
    low: float = -math.inf
    high: float = math.inf

    def transform(self, u: np.ndarray, nominal: Any = None) -> np.ndarray:
        lo, hi = ndtr((self.low - self.mu) / self.sigma), ndtr((self.high - self.mu) / self.sigma)
        x = self.mu + self.sigma * ndtri(lo + u * (hi - lo))
        return np.clip(x, self.low, self.high)


@dataclass(frozen=True)
class RelativeUniform:
    """nominal (1 + U(-gamma, gamma)): a relative error of at most gamma about the nominal value."""

    gamma: float

    def transform(self, u: np.ndarray, nominal: Any = None) -> np.ndarray:
        if nominal is None or isinstance(nominal, bool) or not isinstance(nominal, (int, float)):
            raise ValueError(f"relative_uniform({self.gamma!r}) needs a numeric nominal value, "
                             f"got {nominal!r}")
        return float(nominal) * (1.0 + self.gamma * (2.0 * u - 1.0))


@dataclass(frozen=True)
class Choice:
    """One of ``values``, each with probability 1 / len(values)."""

    values: tuple

    def transform(self, u: np.ndarray, nominal: Any = None) -> np.ndarray:
        """An object array of the chosen values (their Python types kept)."""
        n = len(self.values)
        index = np.minimum((np.asarray(u) * n).astype(np.int64), n - 1)
        table = np.empty(n, dtype=object)
        table[:] = list(self.values)
        return table[index]


RandomVariable = Uniform | Normal | RelativeUniform | Choice


def _number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{what} = {value!r} is not a finite number")
    return float(value)


def parse_variable(text: str) -> RandomVariable:
    """The random variable written as ``text`` (module docstring); ValueError if malformed."""
    malformed = ValueError(f"{text!r} is not a random variable; expected uniform(a, b), "
                           "normal(mu, sigma[, low=A, high=B]), relative_uniform(gamma) or "
                           "choice([v1, v2, ...])")
    try:
        node = ast.parse(text.strip(), mode="eval").body
    except SyntaxError:
        raise malformed from None
    if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)):
        raise malformed
    try:
        args = [ast.literal_eval(a) for a in node.args]
        kwargs = {k.arg: ast.literal_eval(k.value) for k in node.keywords}
    except ValueError:
        raise malformed from None
    name = node.func.id
    shapes = {"uniform": (2, ()), "normal": (2, ("low", "high")),
              "relative_uniform": (1, ()), "choice": (1, ())}
    if name not in shapes:
        raise ValueError(f"{text!r}: unknown distribution {name!r}; allowed: "
                         f"{', '.join(shapes)}")
    n_args, keywords = shapes[name]
    if len(args) != n_args or not set(kwargs) <= set(keywords):
        raise ValueError(f"{text!r}: {name} takes {n_args} argument(s)"
                         + (f" and the keywords {', '.join(keywords)}" if keywords else ""))
    if name == "choice":
        values = args[0]
        if not isinstance(values, (list, tuple)) or not values:
            raise ValueError(f"{text!r}: choice takes a non-empty list of values")
        return Choice(tuple(values))
    nums = [_number(a, f"{text}: argument") for a in args]
    if name == "uniform":
        if not nums[0] < nums[1]:
            raise ValueError(f"{text!r}: uniform(a, b) needs a < b")
        return Uniform(*nums)
    if name == "relative_uniform":
        if not 0.0 <= nums[0] < 1.0:
            raise ValueError(f"{text!r}: relative_uniform(gamma) needs 0 <= gamma < 1")
        return RelativeUniform(nums[0])
    low = float(kwargs.get("low", -math.inf))
    high = float(kwargs.get("high", math.inf))
    if not nums[1] > 0.0 or not low < high or math.isnan(low) or math.isnan(high):
        raise ValueError(f"{text!r}: normal needs sigma > 0 and low < high")
    if not ndtr((high - nums[0]) / nums[1]) > ndtr((low - nums[0]) / nums[1]):
        raise ValueError(f"{text!r}: the bounds [{low}, {high}] hold no probability")
    return Normal(nums[0], nums[1], low, high)


def _words(seed: int, index: int, count: int) -> np.ndarray:
    return np.random.SeedSequence(seed, spawn_key=(index,)).generate_state(count, np.uint64)


def _uniforms(words: np.ndarray) -> np.ndarray:
    return ((words >> np.uint64(11)).astype(float) + 0.5) * 2.0**-53


@dataclass(frozen=True)
class _Block:
    """The noise seeds and the (len(indices), n) uniforms of one attempt at run indices."""

    seeds: np.ndarray
    uniforms: np.ndarray


def _block(seed: int, indices: np.ndarray, n: int, attempt: int) -> _Block:
    first = 1 + attempt * n
    seeds = np.empty(len(indices), dtype=np.int64)
    u = np.empty((len(indices), n))
    for row, i in enumerate(indices):
        words = _words(seed, int(i), first + n)
        seeds[row] = int(words[0] >> np.uint64(33))
        u[row] = _uniforms(words[first:])
    return _Block(seeds, u)


def noise_seeds(seed: int, indices: Sequence[int]) -> np.ndarray:
    """The noise seed of each run index (module docstring), int64 in [0, MAX_SEED]."""
    return _block(seed, np.asarray(indices, dtype=np.int64), 0, 0).seeds


def uniforms(seed: int, indices: Sequence[int], n: int, attempt: int = 0) -> np.ndarray:
    """(len(indices), n) uniforms in (0, 1) of attempt ``attempt`` of each run index."""
    return _block(seed, np.asarray(indices, dtype=np.int64), n, attempt).uniforms


@dataclass(frozen=True)
class Draw:
    """Samples of the variables: ``values[key]`` (one entry per index), the attempt each
    sample was accepted at (0: the first draw) and the noise seeds."""

    indices: np.ndarray
    values: dict[str, np.ndarray]
    attempts: np.ndarray
    seeds: np.ndarray


def draw(seed: int, indices: Sequence[int], variables: Mapping[str, RandomVariable],
         nominal: Mapping[str, Any] | None = None,
         valid: Callable[[dict[str, np.ndarray]], np.ndarray] | None = None) -> Draw:
    """Sample ``variables`` ({key: variable}, in this order) at each run index.

    nominal: {key: nominal value} for relative_uniform.  valid({key: values}) -> boolean
    mask: rejected samples are redrawn (attempt 1, 2, ...; at most MAX_ATTEMPTS; ValueError
    beyond), which samples the distributions restricted to the valid set.
    """
    indices = np.asarray(indices, dtype=np.int64)
    keys = list(variables)
    nominal = nominal or {}

    def transform(u: np.ndarray) -> dict[str, np.ndarray]:
        return {k: variables[k].transform(u[:, j], nominal.get(k)) for j, k in enumerate(keys)}

    first = _block(seed, indices, len(keys), 0)
    values = transform(first.uniforms)
    attempts = np.zeros(len(indices), dtype=np.int64)
    if valid is not None:
        todo = np.nonzero(~np.asarray(valid(values), dtype=bool))[0]
        attempt = 0
        while len(todo):
            attempt += 1
            if attempt > MAX_ATTEMPTS:
                raise ValueError(f"{len(todo)} samples still invalid after {MAX_ATTEMPTS} "
                                 "attempts: the distributions hardly meet the valid set")
            fresh = transform(_block(seed, indices[todo], len(keys), attempt).uniforms)
            for k in keys:
                values[k][todo] = fresh[k]
            attempts[todo] = attempt
            ok = np.asarray(valid(fresh), dtype=bool)
            todo = todo[~ok]
    return Draw(indices, values, attempts, first.seeds)
