"""Random control: spectral targets, Welch estimates, drive synthesis, the loop's aborts (issue 28).

Physics checked with physics: Welch estimates against analytically known spectral matrices and against
scipy's own estimator, the degrees of freedom against the scatter they predict, synthesised records against
their target within the band the averaging allows, a correlated pair's coherence and phase, and a play whose
amplifier gain jumps halfway aborted within a frame and ramped down, nothing measured lost.
"""

from __future__ import annotations

import types

import numpy as np
import pytest
from scipy import signal

from microvib.disturbance.cross_spectra import (chi2_band_db, coherence_noise, compare_spectra, dof_for_band,
                                                noise_rms_db, welch_cpsd)
from microvib.disturbance.spectral_target import SpectralTarget, from_breakpoints
from microvib.errors import InputFileError, LimitError, MicrovibError
from microvib.planning.random_drive import check_random_limits, frame_lines, synthesize

FS = 2000.0


def _mixed_white_noise(n, seed, delay=3):
    """Two channels: ``x1 = e1``, ``x2 = 0.6 x1 delayed by `delay` samples + 0.8 e2`` (white, unit variance),
    whose spectral matrix is known: ``S11 = S22 = 2 / fs``, ``S12 = 0.6 (2 / fs) exp(+i w delay / fs)`` (x1 leads)."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((n + delay, 2))
    x1 = e[delay:, 0]
    x2 = 0.6 * e[:n, 0] + 0.8 * e[delay:, 1]
    return np.column_stack([x1, x2])


def test_welch_is_scipys_estimate_conjugated_and_the_known_spectral_matrix_within_its_statistics():
    x = _mixed_white_noise(400_000, seed=1)
    est = welch_cpsd(x, FS, resolution=4.0)
    f, p12 = signal.csd(x[:, 0], x[:, 1], FS, nperseg=500)
    _, p11 = signal.welch(x[:, 0], FS, nperseg=500)
    assert np.allclose(est.frequencies, f)
    assert np.max(np.abs(est.cpsd[:, 0, 1] - np.conj(p12))) <= 1e-12 * np.max(np.abs(p12))
    assert np.max(np.abs(est.cpsd[:, 0, 0].real - p11)) <= 1e-12 * np.max(p11)
    lines = slice(5, -5)                                       # away from DC and Nyquist
    S11 = 2 / FS
    S12 = 0.6 * S11 * np.exp(1j * 2 * np.pi * f[lines] * 3 / FS)
    db = 10 * np.log10(est.cpsd[lines, 0, 0].real / S11)
    # the dB scatter is what the degrees of freedom predict (chi-square), to a tenth
    assert abs(np.sqrt(np.mean(db ** 2)) / noise_rms_db(est.dof) - 1) < 0.1
    low, high = chi2_band_db(est.dof, 0.99)
    inside = np.mean((db >= low) & (db <= high))
    assert 0.975 <= inside <= 1.0
    ratio = est.cpsd[lines, 0, 1] / S12
    assert abs(np.mean(ratio.real) - 1) < 0.02 and abs(np.mean(ratio.imag)) < 0.02
    g2 = np.abs(est.cpsd[lines, 0, 1]) ** 2 / (est.cpsd[lines, 0, 0].real * est.cpsd[lines, 1, 1].real)
    assert abs(np.mean(g2) - 0.36) < 0.01


def test_the_degrees_of_freedom_predict_the_scatter_of_an_asd_for_several_overlaps():
    x = np.random.default_rng(2).standard_normal((300_000, 1))
    for window, overlap in (("hann", 0.5), ("hann", 0.75), ("boxcar", 0.0)):
        est = welch_cpsd(x, FS, resolution=2.0, window=window, overlap=overlap)
        values = est.cpsd[3:-3, 0, 0].real / (2 / FS)
        measured = 2 / np.var(values)   # a chi-square's nu from its variance, 2 / nu; over ~1000 lines, +-5 %
        assert abs(measured / est.dof - 1) < 0.15, (window, overlap, measured, est.dof)
    assert abs(welch_cpsd(x, FS, resolution=8.0).dof / welch_cpsd(x, FS, resolution=8.0).segments - 1.89) < 0.02


def _plateau(resolution=2.0, coherence=None, phase=None, axes=(0, 1)):
    fb = np.array([20.0, 60.0, 300.0, 600.0])
    asd = np.zeros((4, 6))
    for a in axes:
        asd[:, a] = [1e-4, 4e-4, 4e-4, 1e-4]
    return from_breakpoints(fb, asd, resolution=resolution, coherence=coherence, phase_deg=phase)


def test_a_synthesised_drive_is_its_target_within_the_averaging_seamless_and_gaussian():
    target = _plateau(coherence={(0, 1): [0.7] * 4}, phase={(0, 1): [40.0] * 4})
    lines = frame_lines(FS, target.resolution)
    d = synthesize(target.on_lines(lines)[:, :2, :2], sample_rate=FS, resolution=target.resolution, duration=300.0,
                   seed=3, crest=6.0)
    assert np.allclose(d.rms, target.rms[:2], rtol=1e-12)
    assert np.allclose(np.std(d.drive, axis=0), target.rms[:2], rtol=0.01)
    est = welch_cpsd(d.drive, FS, resolution=target.resolution)
    inner = (target.frequencies > 30) & (target.frequencies < 580)          # the blend smooths the edges' lines
    S = est.at(target.frequencies)[inner]
    T = target.cpsd[inner][:, :2, :2]
    db = 10 * np.log10(np.real(np.einsum("fii->fi", S)) / np.real(np.einsum("fii->fi", T)))
    assert abs(np.sqrt(np.mean(db ** 2)) / noise_rms_db(est.dof) - 1) <= 0.1     # one record: +-6 % (1 sigma)
    g2 = np.abs(S[:, 0, 1]) ** 2 / (S[:, 0, 0].real * S[:, 1, 1].real)
    assert abs(np.mean(g2) - 0.7) < 0.02 and np.max(np.abs(g2 - 0.7)) < 0.1
    phase = np.degrees(np.angle(np.mean(S[:, 0, 1] / np.abs(S[:, 0, 1]))))
    assert abs(phase - 40.0) < 1.0
    # no seams: the variance is the same at the frames' joins as in their middles
    hop = lines.size - 1
    n = d.drive.shape[0] // hop * hop
    blocks = d.drive[:n, 0].reshape(-1, hop)
    joins, middles = blocks[:, :hop // 8].std(), blocks[:, 3 * hop // 8:5 * hop // 8].std()
    assert abs(joins / middles - 1) < 0.02
    z = d.drive[:, 0] / d.rms[0]
    assert abs(np.mean(z ** 4) - 3.0) < 0.1                                   # Gaussian's kurtosis


def test_sigma_clipping_bounds_the_peaks_at_the_crest_factor_and_counts_what_it_clipped():
    target = _plateau()
    lines = frame_lines(FS, target.resolution)
    d = synthesize(target.on_lines(lines), sample_rate=FS, resolution=target.resolution, duration=60.0, seed=4,
                   crest=3.0)
    active = d.rms > 0
    assert np.all(np.max(np.abs(d.drive[:, active]), axis=0) <= 3.0 * d.rms[active] * (1 + 1e-12))
    share = d.clipped[active] / d.drive.shape[0]
    assert np.all((share > 0.0015) & (share < 0.0045))           # two-sided 3 sigma of a Gaussian: 0.27 %


def test_a_target_that_is_not_physical_is_refused_naming_the_line_and_the_axes():
    f = np.arange(1, 5) * 1.0
    S = np.zeros((4, 6, 6), complex)
    for i in range(3):
        S[:, i, i] = 1.0
    S[:, 0, 1] = S[:, 1, 0] = 1.0          # Fx and Fy fully coherent in phase,
    S[:, 0, 2] = S[:, 2, 0] = 1.0          # Fx and Fz too,
    S[:, 1, 2] = S[:, 2, 1] = -1.0         # but Fy and Fz in anti-phase: no such signals exist
    with pytest.raises(MicrovibError, match=r"not positive semi-definite at 1 Hz.*Fx|Fy|Fz"):
        SpectralTarget(f, S)
    S = np.zeros((4, 6, 6), complex)
    S[:, 0, 0], S[:, 3, 3] = 1.0, 1.0
    S[2, 0, 3], S[2, 3, 0] = 1.5, 1.5
    with pytest.raises(MicrovibError, match=r"coherence of Fx-Mx at 3 Hz is 2\.25, above 1"):
        SpectralTarget(f, S)
    S[2, 0, 3], S[2, 3, 0] = 0.5, 0.4
    with pytest.raises(MicrovibError, match="not Hermitian at 3 Hz"):
        SpectralTarget(f, S)
    S[2, 3, 0] = 0.5
    S[1, 3, 3] = -0.1
    with pytest.raises(MicrovibError, match="ASD of Mx at 2 Hz is negative"):
        SpectralTarget(f, S)


def test_a_breakpoint_file_is_read_log_log_and_its_errors_name_the_line_and_column(tmp_path):
    from microvib.files.spectral_target_file import read_spectral_target, write_spectral_target
    path = tmp_path / "spec.csv"
    path.write_text("frequency_hz,Fx_asd,Mz_asd,coherence_Fx_Mz,phase_Fx_Mz_deg\n"
                    "10,1e-4,1e-6,0.5,10\n40,4e-4,4e-6,0.5,10\n160,4e-4,4e-6,0.5,10\n")
    t = read_spectral_target(path, resolution=1.0)
    assert t.frequencies[0] == 10 and t.frequencies[-1] == 160 and t.resolution == 1.0
    # +6 dB/octave from 10 to 40 Hz: 20 Hz is 2e-4 on a straight line in log-log
    assert t.asd[10, 0] == pytest.approx(2e-4, rel=1e-12)
    assert t.coherence()[50, 0, 5] == pytest.approx(0.5, rel=1e-12)
    assert np.degrees(np.angle(t.cpsd[50, 0, 5])) == pytest.approx(10.0, rel=1e-12)
    out = tmp_path / "spec.npz"
    write_spectral_target(out, t)
    back = read_spectral_target(out)
    assert np.array_equal(back.cpsd, t.cpsd) and np.array_equal(back.frequencies, t.frequencies)
    bad = tmp_path / "bad.csv"
    bad.write_text("frequency_hz,Fx_asd,Fy_asd,coherence_Fx_Fy\n10,1e-4,1e-4,0.5\n20,1e-4,1e-4,1.2\n")
    with pytest.raises(InputFileError, match=r"bad.csv, line 3, column 'coherence_Fx_Fy'.*\[0, 1\]"):
        read_spectral_target(bad)
    bad.write_text("frequency_hz,Fx_asd\n10,1e-4\n20,-1e-4\n")
    with pytest.raises(InputFileError, match=r"line 3, column 'Fx_asd'"):
        read_spectral_target(bad)
    npz = tmp_path / "bad.npz"
    np.savez(npz, f=np.arange(3.0) + 1)
    with pytest.raises(InputFileError, match="missing array 'cpsd'"):
        read_spectral_target(npz)


def test_the_averaging_a_tolerance_needs_is_what_the_chi_square_says():
    nu = dof_for_band(1.5, 1000, probability=0.95)
    lo, hi = chi2_band_db(nu, 0.95 ** (1 / 1000))
    assert max(-lo, hi) == pytest.approx(1.5, abs=1e-3)
    # a Monte-Carlo check of the coherence that uncorrelated channels show from averaging alone
    rng = np.random.default_rng(5)
    x = rng.standard_normal((200_000, 2))
    est = welch_cpsd(x, FS, resolution=20.0)
    g2 = np.abs(est.cpsd[2:-2, 0, 1]) ** 2 / (est.cpsd[2:-2, 0, 0].real * est.cpsd[2:-2, 1, 1].real)
    assert 0.95 <= np.mean(g2 <= coherence_noise(est.dof, 0.99)) <= 1.0


def test_a_target_beyond_the_machines_limits_is_refused_before_any_play():
    from microvib.files.model_file import load_model
    from importlib import resources
    rig_model = load_model(resources.files("microvib.data").joinpath("example_rig.toml")).simulator
    big = _plateau(axes=(0, 1, 2))
    big = SpectralTarget(big.frequencies, big.cpsd * 1e5)
    with pytest.raises(LimitError, match=r"force peak .* on leg \d .*above the limit 20 N.*Lower the target by"):
        check_random_limits(rig_model, big.frequencies, big.cpsd)

    class Never:
        def play(self, time, drive):
            raise AssertionError("played")
    from microvib.loop.closed_loop import ClosedLoop
    from microvib.files.rig_file import model_rig
    with pytest.raises(LimitError):
        ClosedLoop(model_rig(load_model(resources.files("microvib.data").joinpath("example_rig.toml")), {}),
                   Never(), big).run()


@pytest.fixture(scope="module")
def example_rig():
    from importlib import resources

    from microvib.files.rig_file import load_rig
    return load_rig(resources.files("microvib.data").joinpath("example_rig.toml")).rig


class _GainJump:
    """A streaming player whose amplifier gain jumps by ``gain`` at ``at`` seconds into its ``play``-th play."""

    def __init__(self, player, play: int, at: float, gain: float):
        self.player, self.play_index, self.at, self.gain, self.plays = player, play, at, gain, 0

    def stream(self, blocks):
        self.plays += 1
        jump = self.plays == self.play_index

        def scaled():
            for t, d in blocks:
                yield t, (d * np.where(t >= self.at, self.gain, 1.0)[:, None] if jump else d)
        return self.player.stream(scaled())


def _fake_loop(player, sample_rate, machine):
    """What RandomControl asks of its loop: settings, player, progress, observer, model, and the play's checks
    (the machine's own declared limits)."""
    from microvib.loop.results import Observer
    from microvib.machine.limits import PlayLimits

    limits = PlayLimits.declared_by(machine, "the rig")
    return types.SimpleNamespace(settings=types.SimpleNamespace(sample_rate=sample_rate), player=player,
                                 progress=lambda m: None, observer=Observer(), model=machine, limits=limits,
                                 check_play=lambda t, d, what: limits.check(machine, t, d, what=what),
                                 clipped_note=lambda: int(getattr(player, "last_clipped", 0) or 0))


def _control(player, settings, sample_rate=10_000.0):
    from microvib.loop.random_control import RandomControl
    rig = player.player.rig if hasattr(player, "player") else player.rig
    loop = _fake_loop(player, sample_rate, rig.machine)
    target = _plateau(resolution=4.0, axes=(0, 1, 2))
    target = SpectralTarget(target.frequencies, 0.05 * target.cpsd)   # tripled, still the linear rig's motion
    return RandomControl(loop, target, settings, lambda f: rig.response(f, sample_rate), rig.machine)


def test_a_play_whose_gain_jumps_halfway_is_aborted_within_a_frame_ramped_down_and_kept(example_rig):
    from microvib.loop.random_control import RandomSettings
    from microvib.machine.rig_player import RigPlayer
    s = RandomSettings(play_duration=6.0, levels_db=(-6.0,), full_level_plays=2, ramp=0.25, shutdown=0.1)
    player = _GainJump(RigPlayer(example_rig), play=2, at=3.0, gain=3.0)
    control = _control(player, s)
    plays = []
    stopped = control.run(plays)
    assert [p.aborted is not None for p in plays] == [False, True], stopped
    first, aborted = plays
    assert "abort" in aborted.aborted and stopped.startswith("play 2 (full level) aborted")
    assert first.comparison is not None and first.measured.shape == (60_000, 6)       # nothing earlier lost
    frame = 1 / control.resolution
    block = frame / 2
    end = aborted.time[-1]
    # the first whole block after the jump tells; the block already asked for plays; then the ramp down
    assert 3.0 < end <= 3.0 + 2 * block + block + s.shutdown + 1e-9, end
    assert end - 3.0 <= frame + block + s.shutdown + 1e-9
    assert aborted.measured.shape == (aborted.time.size, 6) and aborted.drive.shape == (aborted.time.size, 6)
    tail = aborted.drive[-int(s.shutdown * 10_000):]
    assert np.max(np.abs(tail[-5:])) < 1e-3 * np.max(np.abs(tail[:50]))          # ramped down to rest
    assert np.all(np.isfinite(aborted.measured))


def test_the_coherence_sigma_is_the_scatter_of_an_estimated_coherence():
    from microvib.disturbance.cross_spectra import coherence_sigma
    rng = np.random.default_rng(6)
    e = rng.standard_normal((400_000, 2))
    x = np.column_stack([e[:, 0], np.sqrt(0.5) * e[:, 0] + np.sqrt(0.5) * e[:, 1]])     # gamma^2 = 0.5
    est = welch_cpsd(x, FS, resolution=10.0)
    S = est.cpsd[2:-2]
    g2 = np.abs(S[:, 0, 1]) ** 2 / (S[:, 0, 0].real * S[:, 1, 1].real)
    assert abs(np.mean(g2) - 0.5) < 0.01
    assert abs(np.std(g2) / coherence_sigma(0.5, est.dof) - 1) < 0.15


def test_the_loop_corrects_a_model_off_by_3_5_db_and_5_degrees_of_axis_mixing_to_the_averaging_floor():
    """The drive's matrix from a response whose Fz is 1.5 times the machine's and whose Fx and Fy are mixed by
    5 deg: the first play is off by the model's error; the full matrix correction brings every axis to the
    floor of the averaging in one play, the lines and coherences within the bands the averaging allows (the
    lines' of both plays: the drive is corrected from the first's estimate)."""
    from test_loop import _drawn

    from microvib.disturbance.cross_spectra import chi2_band_db
    from microvib.loop.random_control import RandomControl, RandomSettings
    from microvib.machine.rig_player import RigPlayer
    rig, _ = _drawn(41)
    fs = 10_000.0
    target = _plateau(resolution=4.0, axes=(0, 1, 2, 5), coherence={(0, 1): [0.5] * 4})
    target = SpectralTarget(target.frequencies, 0.1 * target.cpsd)
    a = np.radians(5.0)
    R = np.eye(6)
    R[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    R[2, 2] = 1.5
    loop = _fake_loop(RigPlayer(rig), fs, rig.machine)
    settings = RandomSettings(play_duration=8.0, levels_db=(-6.0,), full_level_plays=3)
    control = RandomControl(loop, target, settings, lambda f: R @ rig.response(f, fs), rig.machine)
    plays = []
    stopped = control.run(plays)
    assert plays[0].errors["channels"]["Fz"]["rms_db"] > 2.5                # the model's 3.5 dB, first play
    full = plays[1]
    e = full.errors
    assert full.kind == "full level" and full.aborted is None
    assert all(c["rms_db"] <= 1.3 * e["noise_rms_db"] for c in e["channels"].values()), e["channels"]
    # a line corrected from the first play's estimate carries that estimate's scatter as well as its own: the
    # difference of two estimates of nu dof, whose dB scatter is about one estimate's of nu / 2
    count = 4 * target.frequencies.size
    low, high = chi2_band_db(e["dof"] / 2, 0.99 ** (1 / count))
    assert low <= np.nanmin(full.comparison.db_error) and np.nanmax(full.comparison.db_error) <= high
    assert e["coherence_beyond_band"] <= 0, e
    assert "statistical floor" in stopped
    assert all(sum(p.seconds[k] for k in ("synthesis", "watch", "comparison")) < 10 for p in plays)


@pytest.mark.slow
def test_a_random_campaign_on_the_command_line_keeps_each_play_its_spectrum_and_a_report(tmp_path):
    """The command line's random test on the example rig, short: a level, two plays at full level."""
    import json

    from typer.testing import CliRunner

    from microvib.cli import app
    spec = tmp_path / "spec.csv"
    spec.write_text("# a plateau with roll-offs\nfrequency_hz,Fx_asd,Fy_asd,Mz_asd,coherence_Fx_Mz,phase_Fx_Mz_deg\n"
                    "40,1e-5,1e-5,1e-7,0.6,20\n80,4e-5,4e-5,4e-7,0.6,20\n400,4e-5,4e-5,4e-7,0.6,20\n")
    out = tmp_path / "c"
    result = CliRunner().invoke(app, ["campaign", "--target", str(spec), "--resolution", "4", "--play-duration", "6",
                                      "--levels=-6", "--full-level-plays", "2", "--out", str(out)])
    assert result.exit_code in (0, 3), result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["target_kind"] == "random" and summary["calibration_trusted"]
    assert [p["kind"] for p in summary["plays"]][:2] == ["level -6 dB", "full level"]
    best = summary["final_errors"]
    assert best["rms_db"] <= 1.5 * best["noise_rms_db"], best           # at the averaging's floor
    assert best["coherence_beyond_band"] <= 0
    for p in summary["plays"]:
        assert not p["aborted"] and (out / p["spectrum"]).exists() and (out / p["drive"]).exists()
        assert sum(p["loop_seconds"][k] for k in ("synthesis", "watch", "comparison")) < 10
    spectrum = np.load(out / summary["plays"][-1]["spectrum"])
    assert spectrum["cpsd"].shape == (spectrum["f"].size, 6, 6)
    report = (out / "report.html").read_text()
    assert "ASD per axis" in report and "coherences" in report and "Levels and plays" in report


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["no hold, 1.2 ms", "mount at 180 Hz", "hold, 0.55 ms"])
def test_a_random_target_on_machines_with_another_drive_path_or_a_mount_at_the_floor_by_full_level(kind):
    """The whole loop (excite, identify, calibrate, then the random test) on machines drawn as built, each with
    a drive path or a mount it is not told, with the rig's noise, for the shipped target of a launch
    specification's shape (20 Hz to 1 kHz, six axes, Fx and My coherent), at 4 Hz: its low lines are near the
    suspension modes, so the drive is planned. At full level every axis' RMS dB error is at most 0.5 dB and at
    the averaging's floor, every line within 1.5 dB (or the band the averaging allows over all lines),
    every coherence within its band, and no play is aborted."""
    from importlib import resources

    from test_loop import _design_rig, _zoo_case

    from microvib.files.spectral_target_file import read_spectral_target
    from microvib.loop.closed_loop import ClosedLoop, LoopSettings
    from microvib.loop.random_control import RandomSettings
    from microvib.machine.rig_player import RigPlayer
    target = read_spectral_target(resources.files("microvib.data").joinpath("random_gevs_shape.csv"), 4.0)
    rig, declared = _zoo_case(kind)
    loop = ClosedLoop(_design_rig(declared), RigPlayer(rig), target, LoopSettings(),
                      random=RandomSettings(play_duration=24.0, seed=5))
    result = loop.run()
    assert result.trusted, result.calibration.verdict()
    assert all(p.aborted is None for p in result.plays), result.stopped
    assert [p.level_db for p in result.plays[:3]] == [-12.0, -6.0, -3.0]
    full = [p for p in result.plays if p.kind == "full level"]
    e = full[0].errors
    assert all(c["rms_db"] <= min(0.5, 1.25 * e["noise_rms_db"]) for c in e["channels"].values()), e["channels"]
    low, high = chi2_band_db(e["dof"], 0.99 ** (1 / (6 * target.frequencies.size)))
    assert e["max_abs_db"] <= max(1.5, -low, high), e
    assert e["coherence_beyond_band"] <= 0, e


def test_a_wheels_speed_averaged_spectrum_holds_the_power_its_tones_have_over_the_speeds(tmp_path):
    """The analytic spectral matrix of a wheel whose speed is uniform over 1000-3000 rpm against the tones its
    own wrench() gives at 801 speeds across that range: the same power on every axis; a radial harmonic turning
    with the wheel makes Fx and Fy fully coherent, Fx leading by 90 deg; the command writes it for campaign."""
    import dataclasses
    from importlib import resources

    from typer.testing import CliRunner

    from microvib.cli import app
    from microvib.disturbance.wheel import RPM, SpeedProfile, wheel_tone_table
    from microvib.disturbance.wheel_psd import speed_averaged_cpsd
    from microvib.files.spectral_target_file import read_spectral_target
    from microvib.files.wheel_file import load_wheel
    path = resources.files("microvib.data").joinpath("ithaco_e_wheel.toml")
    wheel = load_wheel(path, (0.0, 0.0, 0.0))
    low, high = 1000 * RPM, 3000 * RPM
    f = np.arange(1.0, 2000.0, 0.05)
    S = speed_averaged_cpsd(wheel, (low, high), f, floor=False)
    power = np.real(np.einsum("fii->i", S)) * 0.05
    tones = np.zeros(6)
    speeds = np.linspace(low, high, 801)
    for speed in speeds:
        t = wheel_tone_table(dataclasses.replace(wheel, speed=SpeedProfile(speed, speed, 0.0)))
        tones += np.sum(t.amplitudes ** 2 / 2, axis=0) / speeds.size
    assert np.allclose(power, tones, rtol=0.01, atol=1e-12 * tones.max())
    on = np.real(S[:, 0, 0]) > 1e-6 * np.real(S[:, 0, 0]).max()
    g2 = np.abs(S[on, 0, 1]) ** 2 / (np.real(S[on, 0, 0]) * np.real(S[on, 1, 1]))
    assert np.allclose(g2, 1.0, atol=1e-9)
    assert np.allclose(np.degrees(np.angle(S[on, 0, 1])), 90.0, atol=1e-6)
    out = tmp_path / "wheel.npz"
    r = CliRunner().invoke(app, ["wheel", "psd", str(path), "--speeds", "1000", "3000", "--out", str(out)])
    assert r.exit_code == 0, r.output
    target = read_spectral_target(out)
    assert target.resolution == 1.0 and np.all(target.rms[[0, 1, 3, 4]] > 0)


def test_random_control_in_the_engine_a_player_of_whole_records_watched_after_its_play():
    """MuJoCo plays the machine (its own integrator, the drive read by spline, noise on the wrench): a player
    without a stream, watched block by block after each play; the small-motion response of the machine
    brings every play to the averaging's floor."""
    pytest.importorskip("mujoco")
    from test_loop import _drawn

    from microvib.loop.random_control import RandomControl, RandomSettings
    from microvib.machine.engine import EnginePlayer
    from microvib.mechanics.small_motion import drive_response
    rig, _ = _drawn(41)
    fs = 10_000.0
    target = _plateau(resolution=4.0, axes=(0, 1, 2, 5))
    target = SpectralTarget(target.frequencies, 0.05 * target.cpsd)
    player = EnginePlayer(rig.machine, noise_density=1e-5, delay=0.0, seed=1)
    assert not hasattr(player, "stream")
    loop = _fake_loop(player, fs, rig.machine)
    control = RandomControl(loop, target, RandomSettings(play_duration=4.0, levels_db=(-6.0,), full_level_plays=2,
                                                         ramp=0.25), lambda f: drive_response(rig.machine, f),
                            rig.machine)
    plays = []
    control.run(plays)
    assert [p.aborted for p in plays] == [None, None]
    assert all(p.errors["rms_db"] <= 1.25 * p.errors["noise_rms_db"] for p in plays), [p.errors for p in plays]


def test_ctrl_c_during_a_play_ramps_the_drive_down_keeps_what_was_measured_and_is_raised(example_rig, monkeypatch):
    from microvib.loop import random_monitor
    from microvib.loop.random_control import RandomSettings
    from microvib.machine.rig_player import RigPlayer
    kept = []
    s = RandomSettings(play_duration=4.0, levels_db=(-6.0,), full_level_plays=1, ramp=0.25, shutdown=0.1)
    control = _control(RigPlayer(example_rig), s)
    control.loop.observer = types.SimpleNamespace(played=kept.append, playing=lambda *a: None)
    block = random_monitor.Monitor.block

    def interrupted(self, t, y):
        if t[0] >= 2.0:
            raise KeyboardInterrupt
        return block(self, t, y)
    monkeypatch.setattr(random_monitor.Monitor, "block", interrupted)
    plays = []
    with pytest.raises(KeyboardInterrupt):
        control.run(plays)
    assert kept == plays and len(plays) == 1 and plays[0].aborted.startswith("interrupted")
    p = plays[0]
    assert 2.0 < p.time[-1] <= 2.0 + 2 * 0.125 + s.shutdown + 1e-9
    assert p.measured.shape == (p.time.size, 6) and np.all(np.isfinite(p.measured))
    assert np.max(np.abs(p.drive[-3:])) < 1e-3 * np.max(np.abs(p.drive))
