"""The response learnt from the plays (microvib.loop.learnt_response): a posterior that a loop can step with
where no model explains the machine."""

import numpy as np
import pytest

from microvib.loop.learnt_response import MIN_SHARE, LearntResponse


def _machine(lines=7, seed=0):
    rng = np.random.default_rng(seed)
    H = rng.normal(size=(lines, 6, 6)) + 1j * rng.normal(size=(lines, 6, 6)) + 4 * np.eye(6)[None]
    return rng, H


def _wrong_prior(H, degrees, scale):
    """A prior off by a rotation and a gain at every line (a delay and sensitivities nobody declared)."""
    return H * scale * np.exp(-1j * np.radians(degrees))


def _loop(H, prior, uncertainty, target, noise, plays, rng, learn=True):
    learnt = LearntResponse(np.arange(H.shape[0]) + 10.0, prior, uncertainty)
    u = np.einsum("lij,lj->li", np.linalg.inv(prior), target)        # the prior's plan
    errors = []
    for _ in range(plays):
        n = noise * (rng.normal(size=target.shape) + 1j * rng.normal(size=target.shape)) / np.sqrt(2)
        y = np.einsum("lij,lj->li", H, u) + n
        if learn:
            learnt.add(u, y, noise**2)
        e = target - y
        errors.append(np.linalg.norm(e, axis=1) / np.linalg.norm(target, axis=1))
        delta, share, _ = learnt.step(e)
        u = u + share[:, None] * delta
    return np.array(errors)


def test_a_prior_100_degrees_off_is_learnt_and_every_line_converges_geometrically():
    """With the prior's phase 100 deg off at every line (its own plan gives 150 % error; stepped with it, the
    error grows), the loop stepping with the learnt response falls below 1e-4 at every line in six plays."""
    rng, H = _machine()
    target = rng.normal(size=(H.shape[0], 6)) + 1j * rng.normal(size=(H.shape[0], 6))
    prior = _wrong_prior(H, 100.0, 1.15)
    errors = _loop(H, prior, np.ones(H.shape[0]), target, 1e-7, 6, rng)
    assert np.all(errors[0] > 1.4)                                   # |1 - e^{-i 100 deg} / 1.15| at each line
    assert np.all(errors[-1] < 1e-4), errors[-1]
    assert np.all(errors[1:].max(axis=1) < 1e-4)         # one play taught it along the drive the error needs
    without = _loop(H, prior, np.ones(H.shape[0]), target, 1e-7, 6, np.random.default_rng(1), learn=False)
    assert np.all(without[-1] > without[0])                          # the prior alone: the error grows


def test_the_posterior_along_a_played_drive_is_the_measurement():
    """One play teaches the response along its drive to the noise (a secant update): ``H_post u = y``, while
    the directions not played keep the prior."""
    rng, H = _machine(lines=3, seed=2)
    prior = _wrong_prior(H, 40.0, 0.9)
    learnt = LearntResponse(np.array([10.0, 20.0, 30.0]), prior, np.ones(3))
    u = rng.normal(size=(3, 6)) + 1j * rng.normal(size=(3, 6))
    y = np.einsum("lij,lj->li", H, u)
    learnt.add(u, y, (1e-4 * np.abs(y)) ** 2)                  # phasors measured to a part in 1e4
    along = np.einsum("lij,lj->li", learnt.mean, u)
    assert np.max(np.abs(along - y) / np.abs(y)) < 1e-6
    other = np.linalg.svd(u[:, None, :].conj())[2][:, -1].conj()    # u^H v = 0: a direction the play left out
    kept = np.einsum("lij,lj->li", learnt.mean, other) - np.einsum("lij,lj->li", prior, other)
    assert np.max(np.abs(kept)) < 1e-6 * np.max(np.abs(y))


def test_six_independent_plays_identify_the_whole_matrix_to_its_noise():
    rng, H = _machine(lines=4, seed=3)
    learnt = LearntResponse(np.arange(4.0) + 1, _wrong_prior(H, 90.0, 2.0), np.ones(4))
    noise = 1e-4
    for _ in range(12):
        u = rng.normal(size=(4, 6)) + 1j * rng.normal(size=(4, 6))
        n = noise * (rng.normal(size=(4, 6)) + 1j * rng.normal(size=(4, 6))) / np.sqrt(2)
        learnt.add(u, np.einsum("lij,lj->li", H, u) + n, noise**2)
    error = np.linalg.norm(learnt.mean - H, axis=(1, 2)) / np.linalg.norm(H, axis=(1, 2))
    stated = learnt.relative_uncertainty() * np.linalg.norm(learnt.mean, ord=2, axis=(1, 2)) / \
        np.linalg.norm(learnt.mean, axis=(1, 2))
    assert np.all(error < 1e-4)
    assert np.all((error > stated / 5) & (error < stated * 5))       # the stated uncertainty is the error's size


def test_the_share_of_a_step_follows_the_uncertainty_and_never_reaches_zero():
    rng, H = _machine(lines=2, seed=4)
    e = rng.normal(size=(2, 6)) + 1j * rng.normal(size=(2, 6))
    unknown = LearntResponse(np.array([1.0, 2.0]), H, np.array([50.0, 50.0]))
    assert np.all(unknown.step(e)[1] == MIN_SHARE)
    exact = LearntResponse(np.array([1.0, 2.0]), H, np.array([1e-6, 1e-6]))
    assert np.all(exact.step(e)[1] > 0.999)
    with pytest.raises(ValueError, match="prior"):
        LearntResponse(np.array([1.0]), H, np.ones(1))
