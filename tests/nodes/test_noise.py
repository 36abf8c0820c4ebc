"""Sensor noise models: statistics, determinism by seed, composition, config errors."""

import numpy as np
import pytest

from nodes.math import noise


def _gen(seed=1):
    return np.random.default_rng(seed)


def test_uniform_fraction_bounds_and_mean():
    m = noise.UniformFraction(0.05, _gen())
    out = np.array([m((10.0, -4.0, 0.0)) for _ in range(20000)])
    assert np.all(np.abs(out[:, 0] - 10.0) <= 0.5)
    assert np.all(np.abs(out[:, 1] + 4.0) <= 0.2)
    assert np.all(out[:, 2] == 0.0)
    assert abs(out[:, 0].mean() - 10.0) < 0.01
    # uniform on [-a, a] has std a / sqrt(3)
    assert out[:, 0].std() == pytest.approx(0.5 / np.sqrt(3.0), rel=0.03)
    assert out[:, 0].max() > 0.49 and out[:, 0].min() < -0.49 + 10.0


def test_gaussian_sigma():
    m = noise.Gaussian(0.1, _gen())
    out = np.array([m((1.0,))[0] for _ in range(20000)])
    assert out.std() == pytest.approx(0.1, rel=0.03)
    assert abs(out.mean() - 1.0) < 0.005


def test_bias_dropout_delay():
    assert noise.Bias(0.2)((1.0, 2.0)) == pytest.approx((1.2, 2.2))
    d = noise.Dropout(0.1, _gen())
    lost = sum(d((1.0,)) is None for _ in range(20000))
    assert lost / 20000 == pytest.approx(0.1, abs=0.01)
    delay = noise.Delay(2)
    assert [delay((float(k),)) for k in range(5)] == [None, None, (0.0,), (1.0,), (2.0,)]


def test_same_seed_same_stream_and_no_global_state():
    cfg = {"gaussian": 0.1, "bias": 0.2, "dropout": 0.1, "delay": 2}
    a = noise.make_noise(cfg, _gen(7))
    np.random.seed(0)
    b = noise.make_noise(cfg, _gen(7))
    np.random.seed(123)
    sa = [a((float(k), 1.0)) for k in range(200)]
    sb = [b((float(k), 1.0)) for k in range(200)]
    assert sa == sb
    c = noise.make_noise(cfg, _gen(8))
    assert [c((float(k), 1.0)) for k in range(200)] != sa


def test_chain_order_does_not_depend_on_mapping_order():
    a = noise.make_noise({"uniform": 0.05, "bias": 1.0}, _gen(3))
    b = noise.make_noise({"bias": 1.0, "uniform": 0.05}, _gen(3))
    sa = [a((10.0,)) for _ in range(50)]
    assert sa == [b((10.0,)) for _ in range(50)]
    # uniform acts on the true value, then the bias: |n - 11| <= 0.5
    assert all(abs(s[0] - 11.0) <= 0.5 for s in sa)


def test_composed_chain_delays_and_drops():
    chain = noise.make_noise({"delay": 1, "dropout": 1.0}, _gen())
    assert all(chain((1.0,)) is None for _ in range(5))
    chain = noise.make_noise({"delay": 1}, _gen())
    assert chain((1.0,)) is None and chain((2.0,)) == (1.0,)
    assert noise.make_noise({}, _gen())((3.0,)) == (3.0,)


@pytest.mark.parametrize(
    ("cfg", "word"),
    [
        ({"uniforn": 0.05}, "uniforn"),
        ({"gaussian": -1}, "gaussian"),
        ({"dropout": 2}, "dropout"),
        ({"delay": 1.5}, "delay"),
    ],
)
def test_bad_config_raises_naming_the_key(cfg, word):
    with pytest.raises(ValueError, match=word):
        noise.make_noise(cfg, _gen())


def test_drawing_in_blocks_keeps_the_stream_of_one_draw_per_sample():
    """Each model draws ahead in blocks (noise.Draws); the values are those of one numpy call
    per sample on the same seed, across block boundaries and mixed sample lengths."""
    sizes = [1, 2, 1, 3, 2] * 700  # 6300 values: several blocks, boundaries mid-sample
    uniform, gaussian = noise.UniformFraction(0.05, _gen(5)), noise.Gaussian(0.3, _gen(6))
    ref_u, ref_g = _gen(5), _gen(6)
    for k, n in enumerate(sizes):
        sample = tuple(float(k + i) - 3.5 for i in range(n))
        w = ref_u.uniform(-1.0, 1.0, n)
        expected = tuple(m + 0.05 * abs(m) * float(x) for m, x in zip(sample, w, strict=True))
        assert uniform(sample) == expected
        w = ref_g.normal(0.0, 0.3, n)
        assert gaussian(sample) == tuple(m + float(x) for m, x in zip(sample, w, strict=True))
    dropout, ref_d = noise.Dropout(0.3, _gen(7)), _gen(7)
    for _ in range(3000):
        assert (dropout((1.0,)) is None) == (ref_d.random() < 0.3)
