"""The C*(N) model comparison recovers the model that made the data."""

import numpy as np
import pytest

from torch_ising.analysis.growth_models import fit_growth_models, growth_verdict

SIZES = np.array([1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024], dtype=float)


def _noisy(y, rel, seed):
    rng = np.random.default_rng(seed)
    return y * (1 + rel * rng.standard_normal(y.size)), 2 * 1.96 * rel * y


def test_logarithmic_growth_is_found_and_called_unbounded():
    y, widths = _noisy(0.5 + 0.15 * np.log(SIZES), 0.01, 0)
    fit = fit_growth_models(SIZES, y, widths)
    assert fit["best"] == "log"
    assert fit["growth"]["log"][0] > 0.1  # b = 0.15 with 1% noise: interval well above 0
    verdict, why = growth_verdict(fit)
    assert verdict == "supported", why


def test_a_plateau_is_found_and_called_bounded():
    y, widths = _noisy(1.6 - 1.0 * SIZES ** -0.8, 0.01, 1)
    fit = fit_growth_models(SIZES, y, widths)
    assert fit["best"] == "saturation"
    assert fit["models"]["saturation"]["params"]["C_inf"] == pytest.approx(1.6, rel=0.03)
    verdict, why = growth_verdict(fit)
    assert verdict == "refuted", why


def test_pure_noise_around_a_constant_is_not_called_growth():
    y, widths = _noisy(np.full(SIZES.size, 1.0), 0.05, 2)
    verdict, _ = growth_verdict(fit_growth_models(SIZES, y, widths))
    assert verdict != "supported"


def test_too_few_sizes_and_bad_shapes():
    assert fit_growth_models(SIZES[:4], np.ones(4)) is None
    assert growth_verdict(None)[0] == "undetermined"
    with pytest.raises(ValueError, match="one length"):
        fit_growth_models(SIZES, np.ones(3))
