"""Spectra and tone extraction against known sines (module microvib.disturbance.spectrum)."""

import numpy as np
import pytest

from microvib.disturbance.spectrum import amplitude_spectrum, extract_tones


def test_spectrum_peak_is_sine_amplitude_and_parseval_holds():
    """A sine of amplitude A on a bin peaks at A, and the Hann-windowed spectrum's power is the variance.

    With the periodic Hann window a tone on a bin shows in three bins, A and A/2 on either side, so
    ``sum(a^2) / 2`` is the variance times the window's equivalent noise bandwidth, 1.5 bins.
    """
    fs, n = 1000.0, 4000
    t = np.arange(n) / fs
    signal = 0.7 * np.sin(2 * np.pi * 50 * t) + 0.2 * np.cos(2 * np.pi * 120 * t)
    f, a = amplitude_spectrum(t, signal[:, None])
    assert a[np.argmin(abs(f - 50)), 0] == pytest.approx(0.7, rel=1e-12)
    assert a[np.argmin(abs(f - 120)), 0] == pytest.approx(0.2, rel=1e-12)
    assert np.sum(a[:, 0] ** 2) / 2 / 1.5 == pytest.approx(np.var(signal), rel=1e-12)


def test_extract_tones_recovers_amplitude_and_phase_off_the_bins():
    """Known frequencies make the fit exact for any window: no bin, no leakage, slow drift absorbed."""
    rng = np.random.default_rng(4)
    t = np.arange(3001) / 2000.0
    freqs = np.array([47.3, 101.9])
    amps, phases = rng.uniform(0.1, 1.0, (2, 3)), rng.uniform(-np.pi, np.pi, (2, 3))
    signal = sum(amps[k] * np.sin(2 * np.pi * freqs[k] * t[:, None] + phases[k]) for k in range(2))
    signal = signal + 1e-3 * (t[:, None] - 0.7) ** 3          # a slow drift, absorbed by the polynomials
    phasors = extract_tones(t, signal, freqs)
    np.testing.assert_allclose(np.abs(phasors), amps, rtol=1e-9)
    np.testing.assert_allclose(np.angle(phasors), phases, atol=1e-9)


def test_series_rfft_is_numpys_transform_kept_by_content(monkeypatch):
    """The kept transform is numpy's to the bit, read-only, found again by the series' content (a copy finds it,
    a change of one sample does not), and the kept bytes stay under their bound."""
    from microvib.disturbance import spectrum
    monkeypatch.setattr(spectrum, "_kept_rfft", type(spectrum._kept_rfft)())
    rng = np.random.default_rng(11)
    x = rng.normal(size=(spectrum.RFFT_KEEP_FROM + 1, 6))
    X = spectrum.series_rfft(x)
    assert np.array_equal(X, np.fft.rfft(x, axis=0)) and not X.flags.writeable
    assert spectrum.series_rfft(x.copy()) is X
    changed = x.copy()
    changed[123, 4] += 1e-12
    Xc = spectrum.series_rfft(changed)
    assert Xc is not X and np.array_equal(Xc, np.fft.rfft(changed, axis=0))
    short = x[:100]
    assert np.array_equal(spectrum.series_rfft(short), np.fft.rfft(short, axis=0))
    monkeypatch.setattr(spectrum, "RFFT_KEPT_BYTES", 3 * X.nbytes)
    for k in range(5):
        spectrum.series_rfft(x + k)
    assert sum(v.nbytes for v in spectrum._kept_rfft.values()) <= 3 * X.nbytes
