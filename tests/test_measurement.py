"""The rig's measuring chain (microvib.machine.measurement) against known signals, spectra and its own blocks."""

import numpy as np
import pytest
from scipy import signal

from microvib.errors import ModelError
from microvib.machine.measurement import MeasurementChain
from microvib.disturbance.spectrum import extract_tones

FS = 20_000.0


def test_white_noise_has_the_specified_one_sided_density():
    density = np.array([1e-3, 2e-3, 5e-4, 1e-4, 3e-4, 2e-5])
    chain = MeasurementChain(6, FS, noise_density=density, seed=11)
    noise = chain.start().measure(np.zeros((2**17, 6)))
    f, psd = signal.welch(noise, fs=FS, nperseg=4096, axis=0)          # one-sided density [unit^2/Hz]
    band = (f > 10) & (f < 0.45 * FS)
    np.testing.assert_allclose(psd[band].mean(axis=0), density**2, rtol=0.10)


def test_sensor_dynamics_give_unit_gain_at_dc_and_the_continuous_second_order_response():
    chain = MeasurementChain(6, FS, natural_frequency=2500.0, damping_ratio=0.05)
    assert abs(chain.analog_response([0.0])[0, 0]) == pytest.approx(1.0, rel=1e-12)
    wn = 2 * np.pi * 2500.0
    f = np.array([250.0, 900.0, 2500.0])
    s = 2j * np.pi * f
    np.testing.assert_allclose(chain.analog_response(f)[:, 0], wn**2 / (s**2 + 0.1 * wn * s + wn**2), rtol=1e-12)


def test_the_anti_alias_filter_is_the_analog_butterworth():
    chain = MeasurementChain(6, FS, anti_alias_hz=4000.0, anti_alias_order=4)
    h = chain.analog_response([0.0, 4000.0, 8000.0])[:, 0]
    assert abs(h[0]) == pytest.approx(1.0, rel=1e-12)
    assert abs(h[1]) == pytest.approx(2**-0.5, rel=1e-9)                 # -3 dB at the corner
    assert abs(h[2]) == pytest.approx((1 + 2.0**8) ** -0.5, rel=1e-9)    # fourth order: 1 / sqrt(1 + 2^8) an octave up
    b, a = signal.butter(5, 2 * np.pi * 1000.0, analog=True)             # odd orders too, against scipy's design
    f = np.array([100.0, 900.0, 1500.0, 3000.0])
    expected = signal.freqs(b, a, worN=2 * np.pi * f)[1]
    np.testing.assert_allclose(MeasurementChain(6, FS, anti_alias_hz=1000.0, anti_alias_order=5)
                               .analog_response(f)[:, 0], expected, rtol=1e-10)


@pytest.mark.parametrize("rate", [FS, 4 * FS])
def test_a_tone_through_the_chain_is_the_continuous_response_to_the_linear_interpolations_loss(rate):
    """The chain integrates its continuous filters exactly for a signal linear between samples: a sampled tone
    comes out as H(i 2 pi f) times the linear interpolation's sinc^2(f / rate) ~ 1 - (pi f / rate)^2 / 3."""
    chain = MeasurementChain(8, rate, natural_frequency=1500.0, damping_ratio=0.05, anti_alias_hz=5000.0,
                             mount_frequency=300.0, mount_damping_ratio=0.03)
    t = np.arange(int(0.5 * rate)) / rate
    for f in (610.0, 1500.0, 2000.0):
        measured = chain.start().measure(np.sin(2 * np.pi * f * t)[:, None] * np.ones(8))
        phasor = extract_tones(t, measured, [f], (0.25, 0.5))[0]
        expected = chain.analog_response([f])[0] * np.sinc(f / rate) ** 2
        np.testing.assert_allclose(phasor, expected, rtol=2e-5 * (FS / rate) + 5e-6)


def test_a_step_between_samples_gives_the_resonances_step_response():
    """A jump at a sample (its values just before and after given) is integrated exactly: the second-order
    sensor's step response 1 - e^{-zeta wn t} (cos wd t + zeta wn / wd sin wd t) at every sample."""
    fn, zeta = 2500.0, 0.05
    chain = MeasurementChain(6, FS, natural_frequency=fn, damping_ratio=zeta)
    after = np.ones((200, 6))
    before = after.copy()
    before[0] = 0.0                                          # the step at t = 0
    out = chain.start().measure(after, before)[:, 0]
    t = np.arange(200) / FS
    wn = 2 * np.pi * fn
    wd = wn * np.sqrt(1 - zeta**2)
    exact = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    np.testing.assert_allclose(out, exact, rtol=0, atol=1e-12)


def test_sensitivity_and_cross_talk_act_as_a_matrix():
    rng = np.random.default_rng(5)
    cross = np.eye(8) + 0.01 * rng.normal(size=(8, 8))
    np.fill_diagonal(cross, 1.0)
    errors = rng.uniform(-0.03, 0.03, 8)
    chain = MeasurementChain(8, FS, sensitivity_error=errors, cross_talk=cross)
    x = rng.normal(size=(10, 8))
    np.testing.assert_allclose(chain.start().measure(x), (x * (1 + errors)) @ cross.T, rtol=1e-14)


def test_latency_delays_by_whole_samples():
    chain = MeasurementChain(6, FS, latency=2.6e-4)           # 5.2 samples: applied as 5
    x = np.arange(60, dtype=float)[:, None] * np.ones(6)
    measured = chain.start().measure(x)
    assert chain.latency_samples == 5
    np.testing.assert_array_equal(measured[5:], x[:-5])
    np.testing.assert_array_equal(measured[:5], 0.0)


def test_measuring_in_blocks_is_measuring_whole():
    chain = MeasurementChain(8, FS, natural_frequency=3000.0, damping_ratio=0.03, noise_density=np.full(8, 1e-3),
                             anti_alias_hz=5000.0, latency=1e-4, seed=4, mount_frequency=400.0,
                             mount_damping_ratio=0.02)
    x = np.random.default_rng(1).normal(size=(5000, 8))
    whole = chain.start().measure(x)
    run = chain.start()
    pieces = np.concatenate([run.measure(x[s:s + 777]) for s in range(0, x.shape[0], 777)])
    np.testing.assert_allclose(pieces, whole, rtol=0, atol=1e-12)


@pytest.mark.parametrize("kwargs,field", [({"channels": 7}, "measurement.kind"),
                                          ({"natural_frequency": -15.0}, "measurement.natural_frequency"),
                                          ({"natural_frequency": 1e3, "damping_ratio": 0.0},
                                           "measurement.damping_ratio"),
                                          ({"mount_frequency": 0.0}, "measurement.mount_frequency"),
                                          ({"mount_damping_ratio": 0.1}, "measurement.mount_damping_ratio"),
                                          ({"anti_alias_order": 0}, "measurement.anti_alias_order"),
                                          ({"anti_alias_hz": -1.0}, "measurement.anti_alias_hz"),
                                          ({"noise_density": -1.0}, "measurement.noise_density"),
                                          ({"cross_talk": np.ones((6, 6)) * 2}, "measurement.cross_talk")])
def test_bad_chains_name_the_key(kwargs, field):
    args = {"channels": 6, "sample_rate": FS, **kwargs}
    with pytest.raises(ModelError) as info:
        MeasurementChain(**args)
    assert info.value.field == field
