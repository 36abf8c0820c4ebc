"""Sensor noise models, each drawing from its own ``numpy.random.Generator`` (never global state).

A model maps one sample (a tuple of floats, e.g. (x, y) of a position fix) to a noisy sample,
or to ``None`` when the sample is lost. ``make_noise`` composes a chain from a config mapping
such as ``{"uniform": 0.05}`` (the paper's "zero mean uniform random noise ... roughly 5 % of
the measurements", Section 5) or ``{"gaussian": 0.1, "bias": 0.2, "dropout": 0.1, "delay": 2}``.
The chain applies, in this fixed order whatever the mapping's order: uniform, gaussian, bias,
delay, dropout.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping

import numpy as np

Sample = tuple[float, ...]

BLOCK = 1024
"""Draws taken from a generator at once: one numpy call per block instead of one per sample."""


class Draws:
    """The values of one distribution of ``rng``, drawn ``BLOCK`` at a time and handed out in
    order: the same stream, value for value, as one call per sample (numpy fills an array by
    drawing its elements one after another), at the cost of a list index."""

    def __init__(self, draw: Callable[[int], np.ndarray]) -> None:
        self.draw = draw
        self.values: list[float] = []
        self.next = 0

    def take(self, n: int) -> list[float]:
        """The next ``n`` values of the stream, as Python floats."""
        i = self.next
        j = i + n
        if j > len(self.values):
            self.values = self.values[i:] + self.draw(max(BLOCK, n)).tolist()
            i, j = 0, n
        self.next = j
        return self.values[i:j]

    def one(self) -> float:
        """The next value of the stream."""
        i = self.next
        if i >= len(self.values):
            self.values = self.draw(BLOCK).tolist()
            i = 0
        self.next = i + 1
        return self.values[i]


class UniformFraction:
    """Zero-mean uniform noise of amplitude ``fraction`` |m| on each element m (Section 5)."""

    def __init__(self, fraction: float, rng: np.random.Generator) -> None:
        if fraction < 0.0:
            raise ValueError(f"uniform: fraction must be >= 0, got {fraction}")
        self.fraction = float(fraction)
        self.rng = rng
        self.draws = Draws(lambda n: rng.uniform(-1.0, 1.0, n))

    def __call__(self, sample: Sample) -> Sample:
        """Return m + U(-fraction |m|, +fraction |m|) for each element m."""
        f = self.fraction
        if len(sample) == 1:
            (m,) = sample
            return (m + f * abs(m) * self.draws.one(),)
        w = self.draws.take(len(sample))
        return tuple([m + f * abs(m) * k for m, k in zip(sample, w, strict=True)])


class Gaussian:
    """Zero-mean Gaussian noise with standard deviation ``sigma`` (units of the measurement)."""

    def __init__(self, sigma: float, rng: np.random.Generator) -> None:
        if sigma < 0.0:
            raise ValueError(f"gaussian: sigma must be >= 0, got {sigma}")
        self.sigma = float(sigma)
        self.rng = rng
        self.draws = Draws(lambda n: rng.normal(0.0, self.sigma, n))

    def __call__(self, sample: Sample) -> Sample:
        """Return m + N(0, sigma^2) for each element m."""
        w = self.draws.take(len(sample))
        return tuple([m + k for m, k in zip(sample, w, strict=True)])


class Bias:
    """Constant additive bias ``bias`` (units of the measurement) on every element."""

    def __init__(self, bias: float) -> None:
        self.bias = float(bias)

    def __call__(self, sample: Sample) -> Sample:
        """Return m + bias for each element m."""
        return tuple(m + self.bias for m in sample)


class Dropout:
    """Lose a whole sample with probability ``p``."""

    def __init__(self, p: float, rng: np.random.Generator) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"dropout: probability must be in [0, 1], got {p}")
        self.p = float(p)
        self.rng = rng
        self.draws = Draws(rng.random)

    def __call__(self, sample: Sample | None) -> Sample | None:
        """Return ``None`` with probability p, else the sample unchanged."""
        if sample is None or self.draws.one() < self.p:
            return None
        return sample


class Delay:
    """Fixed delay of ``samples`` samples: returns the sample taken that many calls ago.

    Its state is the FIFO of pending samples; until it has filled, it returns ``None`` (the
    sensor has produced nothing old enough yet).
    """

    def __init__(self, samples: int) -> None:
        if int(samples) != samples or samples < 0:
            raise ValueError(
                f"delay: expected a non-negative whole number of samples, got {samples}"
            )
        self.samples = int(samples)
        self.fifo: deque[Sample | None] = deque()

    def __call__(self, sample: Sample | None) -> Sample | None:
        """Push this sample and pop the one ``samples`` calls old (``None`` while filling)."""
        if self.samples == 0:
            return sample
        self.fifo.append(sample)
        if len(self.fifo) > self.samples:
            return self.fifo.popleft()
        return None


Model = Callable[[Sample], Sample | None]

_FACTORIES: dict[str, Callable[[float, np.random.Generator], Model]] = {
    "uniform": lambda v, g: UniformFraction(v, g),
    "gaussian": lambda v, g: Gaussian(v, g),
    "bias": lambda v, g: Bias(v),
    "delay": lambda v, g: Delay(v),
    "dropout": lambda v, g: Dropout(v, g),
}
_ORDER = tuple(_FACTORIES)


class NoiseChain:
    """A fixed sequence of models; a sample lost by one stage (``None``) stays lost."""

    def __init__(self, models: list[Model]) -> None:
        self.models = models

    def __call__(self, sample: Sample) -> Sample | None:
        """Apply each model in turn; the delay stage still sees lost samples (it keeps time)."""
        out: Sample | None = tuple(map(float, sample))
        for model in self.models:
            if out is None and not isinstance(model, Delay):
                return None
            out = model(out)  # type: ignore[arg-type]
        return out


def make_noise(config: Mapping[str, float] | None, rng: np.random.Generator) -> NoiseChain:
    """Compose a ``NoiseChain`` from a config mapping; unknown keys raise ValueError naming them.

    Each stochastic stage gets its own child generator spawned from ``rng``, so adding a stage
    does not change the stream another stage draws.
    """
    config = dict(config or {})
    for key in config:
        if key not in _ORDER:
            raise ValueError(f"unknown noise model {key!r} (known: {', '.join(_ORDER)})")
    children = rng.spawn(len(_ORDER))
    return NoiseChain(
        [
            _FACTORIES[key](config[key], child)
            for key, child in zip(_ORDER, children, strict=True)
            if key in config
        ]
    )
