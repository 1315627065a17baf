"""Zero-phase low-pass: passband gain 1, Butterworth attenuation, zero phase."""

import numpy as np
import pytest

from app.analysis.prefilter import butterworth_gain, lowpass_zero_phase

FS = 1000.0


def test_passband_gain_is_one_for_a_slow_tone():
    t = np.arange(4000) / FS
    x = np.sin(2 * np.pi * 1.0 * t)
    y = lowpass_zero_phase(x, FS, 20.0)
    inner = slice(500, -500)
    assert np.max(np.abs(y[inner] - x[inner])) < 1e-3


@pytest.mark.parametrize("f_hz", [40.0, 60.0, 100.0])
def test_tone_above_cutoff_attenuated_by_the_butterworth_formula(f_hz):
    t = np.arange(8000) / FS
    x = np.sin(2 * np.pi * f_hz * t)
    y = lowpass_zero_phase(x, FS, 20.0, order=4)
    inner = slice(1000, -1000)
    measured = np.sqrt(2.0 * np.mean(y[inner] ** 2))
    # Digital Butterworth (bilinear, pre-warped): |H|^2 of one pass, which the two passes apply.
    ratio = np.tan(np.pi * f_hz / FS) / np.tan(np.pi * 20.0 / FS)
    expected = 1.0 / (1.0 + ratio**8)
    assert measured == pytest.approx(expected, rel=0.02)
    assert float(butterworth_gain(f_hz, 20.0, FS)) == pytest.approx(expected)


def test_zero_phase_symmetric_pulse_stays_symmetric_and_in_place():
    n = 2001
    t = (np.arange(n) - 1000) / FS
    pulse = np.exp(-0.5 * (t / 0.05) ** 2)
    y = lowpass_zero_phase(pulse, FS, 10.0)
    assert int(np.argmax(y)) == 1000
    np.testing.assert_allclose(y, y[::-1], atol=1e-9)


def test_none_is_identity_and_bad_cutoffs_refused():
    x = np.random.default_rng(0).standard_normal((3, 100))
    np.testing.assert_array_equal(lowpass_zero_phase(x, FS, None), x)
    with pytest.raises(ValueError):
        lowpass_zero_phase(x, FS, 600.0)
    with pytest.raises(ValueError):
        lowpass_zero_phase(x, FS, 0.0)


def test_white_noise_variance_reduced_by_the_filter_bandwidth():
    """Noise power after the filter = integral of |H|^2 over the band (closed form for large order)."""
    rng = np.random.default_rng(1)
    x = rng.standard_normal((20, 5000))
    y = lowpass_zero_phase(x, FS, 20.0)[:, 500:-500]
    f = np.linspace(0.0, FS / 2, 200001)
    expected = np.trapezoid(butterworth_gain(f[:-1], 20.0, FS) ** 2, f[:-1]) / (FS / 2)
    assert y.var() == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("shape", [(3000,), (15, 2000), (4, 3, 500)])
@pytest.mark.parametrize("order", [3, 4])
def test_equals_scipy_sosfiltfilt_bit_for_bit(shape, order):
    """The cached-state implementation is scipy's sosfiltfilt, not an approximation of it."""
    import scipy.signal

    x = np.random.default_rng(1).standard_normal(shape).cumsum(axis=-1)
    sos = scipy.signal.butter(order, 10.0, fs=FS, output="sos")
    np.testing.assert_array_equal(
        lowpass_zero_phase(x, FS, 10.0, order=order), scipy.signal.sosfiltfilt(sos, x, axis=-1)
    )


def test_shortest_filtered_record_is_scipys_limit():
    import scipy.signal

    from app.analysis.prefilter import min_samples_to_filter

    n = min_samples_to_filter()
    sos = scipy.signal.butter(4, 10.0, fs=FS, output="sos")
    x = np.random.default_rng(2).standard_normal(n)
    np.testing.assert_array_equal(lowpass_zero_phase(x, FS, 10.0), scipy.signal.sosfiltfilt(sos, x))
    with pytest.raises(ValueError):
        scipy.signal.sosfiltfilt(sos, x[:-1])  # one sample fewer: scipy refuses, we pass it through
