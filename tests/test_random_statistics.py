"""Random control's statistics true to the drive it plays (issue 39).

By Monte Carlo: the scatter of 0 dB plays of the synthesised drive against the floor the loop judges them by, a
line's and a band mean's; the bias test's false alarms on plays with no bias; and a smooth systematic error of
0.3 dB RMS, which hides under a line's scatter, found and corrected to the floor within two plays.
"""

from __future__ import annotations

import types

import numpy as np
import pytest
from scipy import signal

from microvib.disturbance.cross_spectra import (compare_spectra, line_correlation, noise_rms_db,
                                                welch_cpsd)
from microvib.disturbance.spectral_bias import band_dof, bias_test
from microvib.disturbance.spectral_target import SpectralTarget
from microvib.planning.random_drive import frame_lines, hermitian_sqrt, synthesize

FS, DF = 2000.0, 4.0


def _target(mixed: bool):
    lines = frame_lines(FS, DF)
    inside = (lines >= 40) & (lines <= 600)
    A = np.eye(6) + (0.3 * np.random.default_rng(0).standard_normal((6, 6)) if mixed else 0.0)
    S = np.zeros((lines.size, 6, 6), complex)
    S[inside] = A @ A.T * 1e-4
    return lines, inside, S


def _phasor_drive(S, duration, seed):
    """The drive as it was drawn before: unit phasors of random phase, blended as :func:`synthesize` blends."""
    n = 2 * (S.shape[0] - 1)
    hop, L = n // 2, hermitian_sqrt(S)
    window = np.sin(np.pi * (np.arange(n) + 0.5) / n)
    rng = np.random.default_rng(seed)
    samples = int(duration * FS)
    out = np.zeros(((samples + hop) // hop * hop + 2 * n, 6))
    for k in range((samples + hop) // hop + 1):
        X = n * np.sqrt(DF / 2) * np.einsum("fij,fj->fi", L, np.exp(2j * np.pi * rng.random((S.shape[0], 6))))
        out[k * hop:k * hop + n] += window[:, None] * np.fft.irfft(X, n=n, axis=0)
    return out[hop:hop + samples]


def _scatter(drives, lines, inside, S):
    """Over the plays: a line's RMS dB error over its floor, a band mean's over its floor, the bias test's mean
    statistic over its bands and its false alarms (interior lines: the blend smooths the band's two edges)."""
    target = SpectralTarget(lines[inside], S[inside])
    line, band, floors, band_floors, T, alarms = [], [], [], [], [], 0
    for drive in drives:
        c = compare_spectra(target, welch_cpsd(drive, FS, resolution=DF))
        line.append(np.mean(c.db_error[3:-3] ** 2))
        floors.append(noise_rms_db(c.dof) ** 2)
        b = bias_test(c)
        band.append(np.mean(b.band_rms_db ** 2))
        band_floors.append(b.band_floor_db ** 2)
        T.append(np.mean(b.statistic) / b.bands)
        alarms += int(np.any(b.significant))
    return (np.sqrt(np.mean(line) / np.mean(floors)), np.sqrt(np.mean(band) / np.mean(band_floors)),
            float(np.mean(T)), alarms)


@pytest.mark.parametrize("mixed", [False, True], ids=["independent axes", "mixed axes"])
def test_the_floor_is_the_scatter_of_0_db_plays_of_the_drive_played(mixed):
    """Forty 20 s plays of the synthesised drive: a line's scatter within 5 % of ``noise_rms_db``, a band
    mean's within 5 % of its floor, the bias statistic its chi-square's mean, false alarms at their rate; the
    unit-phasor drive the loop drew before scatters at 0.80-0.92 of the floor, which this check tells."""
    lines, inside, S = _target(mixed)
    plays = 40
    drives = [synthesize(S, sample_rate=FS, resolution=DF, duration=20.0, seed=s, crest=10.0).drive
              for s in range(plays)]
    line, band, T, alarms = _scatter(drives, lines, inside, S)
    assert abs(line - 1) <= 0.05, line
    assert abs(band - 1) <= 0.05, band
    assert abs(T - 1) <= 0.1, T
    assert alarms <= 3, alarms                        # 0.4 expected at the test's 1 % per play
    before, _, _, _ = _scatter([_phasor_drive(S, 20.0, s) for s in range(10)], lines, inside, S)
    assert before < 0.95, before


def test_the_line_correlation_is_the_scatter_of_neighbouring_lines():
    """The correlation of a Welch estimate's lines one and two apart, from the estimator's construction, against
    white noise's estimates."""
    x = np.random.default_rng(3).standard_normal((400_000, 1))
    est = welch_cpsd(x, FS, resolution=DF)
    a = est.cpsd[5:-5, 0, 0].real
    rho = line_correlation(signal.get_window("hann", int(FS / DF)), int(FS / DF) // 2, est.segments, 3)
    for k in (1, 2):
        measured = np.corrcoef(a[:-k], a[k:])[0, 1]
        assert abs(measured - rho[k]) < 0.04, (k, measured, rho[k])
    assert band_dof(est.dof, rho, 1) == pytest.approx(est.dof)
    assert band_dof(est.dof, rho, 16) == pytest.approx(
        est.dof * 16 / (1 + sum(2 * (1 - k / 16) * rho[k] for k in (1, 2, 3))), rel=1e-9)


@pytest.fixture(scope="module")
def example_rig():
    from importlib import resources

    from microvib.files.rig_file import load_rig
    return load_rig(resources.files("microvib.data").joinpath("example_rig.toml")).rig


class _Rippled:
    """A linear machine whose measured wrench is the drive mixed by ``A`` and shaped by a smooth gain ripple
    of ``ripple_db`` RMS in ASD, the same on every axis, that the model does not know."""

    def __init__(self, A, ripple_db, period_hz):
        self.A, self.ripple_db, self.period = A, ripple_db, period_hz

    def gain_db(self, f):
        return np.sqrt(2) * self.ripple_db * np.sin(2 * np.pi * f / self.period + 0.4)

    def play(self, time, drive):
        y = np.asarray(drive) @ self.A.T
        f = np.fft.rfftfreq(y.shape[0], time[1] - time[0])
        return np.fft.irfft(np.fft.rfft(y, axis=0) * 10 ** (self.gain_db(f) / 20)[:, None], n=y.shape[0], axis=0)


def test_a_0_3_db_bias_under_the_line_scatter_is_found_and_corrected_to_the_floor_in_two_plays(example_rig):
    """A smooth ripple of 0.3 dB RMS on every axis, where a line's floor is 0.42 dB (so a line's RMS error is
    about 1.2 times its floor, within chance of a stop rule on lines alone): the band means tell the bias
    (their mean over the axes within 0.05 dB of its size); the second play is at the floor, its bias test passed."""
    from microvib.loop.random_control import FLOOR_STOP, RandomControl, RandomSettings
    from microvib.loop.results import Observer
    from microvib.machine.limits import PlayLimits
    fs = 2000.0
    A = np.eye(6) + 0.2 * np.random.default_rng(5).standard_normal((6, 6))
    player = _Rippled(A, 0.3, 160.0)
    machine = example_rig.machine
    limits = PlayLimits.declared_by(machine, "the rig")
    told = []
    loop = types.SimpleNamespace(settings=types.SimpleNamespace(sample_rate=fs), player=player, progress=told.append,
                                 observer=Observer(), model=machine, limits=limits,
                                 check_play=lambda t, d, what: limits.check(machine, t, d, what=what),
                                 clipped_note=lambda: 0)
    f = np.arange(20.0, 600.0 + 1, 2.0)
    S = np.zeros((f.size, 6, 6), complex)
    S[:] = np.eye(6) * 1e-4
    target = SpectralTarget(f, S)
    settings = RandomSettings(play_duration=30.0, levels_db=(), full_level_plays=4, seed=11)
    control = RandomControl(loop, target, settings, lambda freq: np.broadcast_to(A, (np.size(freq), 6, 6)), machine)
    plays = []
    stopped = control.run(plays)
    first = plays[0].errors
    truth = np.sqrt(np.mean(player.gain_db(f) ** 2))
    assert set(first["biased_axes"]) == {"Fx", "Fy", "Fz", "Mx", "My", "Mz"}, first
    each = list(first["bias_rms_db_axes"].values())
    assert np.mean(each) == pytest.approx(truth, abs=0.05) and max(each) <= truth + 0.12, (each, truth)
    assert len(plays) == 2 and "statistical floor after 2 plays" in stopped, stopped
    second = plays[1].errors
    assert not second["biased_axes"], second
    # what is left is about the first estimate's own scatter at the band scale (b sigma_b, 0.1 dB here)
    assert np.mean(list(second["bias_rms_db_axes"].values())) <= 0.5 * np.mean(each), second["bias_rms_db_axes"]
    assert second["rms_db"] <= FLOOR_STOP * second["noise_rms_db"]
    assert any("a bias smooth across frequency" in m for m in told)


@pytest.mark.parametrize("mz", [1e-11, 1e-9], ids=["Mz under the noise", "Mz near the noise"])
def test_an_axis_near_or_under_the_measured_noise_is_named_before_any_play_and_never_aborts_the_test(mz, example_rig):
    """The whole loop on the example rig (its force plate's noise, 2e-4 N m RMS on Mz in the band) for a target
    whose Mz is small next to the other axes (the trial that filed the issue aborted at 0.088 s of its first
    play on the noise). Under the noise (6e-5 N m RMS): Mz is named before the first play, with the level it
    would need, and left uncontrolled, judged by no play. Near it (6e-4 N m RMS): the noise's share is named
    and each play is judged against the target plus the noise. No play is aborted."""
    from microvib.loop.closed_loop import ClosedLoop, LoopSettings
    from microvib.loop.random_control import RandomSettings
    from microvib.machine.rig_player import RigPlayer
    f = np.arange(40.0, 401.0, 4.0)
    S = np.zeros((f.size, 6, 6), complex)
    S[:, [0, 1, 2], [0, 1, 2]] = [1e-5, 1e-5, 1e-4]
    S[:, 5, 5] = mz
    told = []
    loop = ClosedLoop(example_rig, RigPlayer(example_rig), SpectralTarget(f, S), LoopSettings(),
                      random=RandomSettings(play_duration=6.0, levels_db=(-12.0, -6.0), full_level_plays=1),
                      progress=told.append)
    result = loop.run()
    before = told[:next(i for i, m in enumerate(told) if m.startswith("play 1"))]
    named = [m.strip() for m in before if m.strip().startswith("Mz:")]
    assert len(result.plays) == 3 and all(p.aborted is None for p in result.plays), result.stopped
    if mz < 1e-10:
        assert named and "lies under the measurement's noise" in named[0] and "would need +" in named[0], told
        assert "uncontrolled" in named[0]
        for p in result.plays:
            assert p.errors["uncontrolled"] == ["Mz"] and "Mz" not in p.errors["channels"]
            assert p.comparison.active.tolist() == [True, True, True, False, False, False]
    else:
        assert named and "judged against the target plus that noise" in named[0], told
        assert all(p.errors["uncontrolled"] == [] and "Mz" in p.errors["channels"] for p in result.plays)
    assert "inf" not in " ".join(told)
