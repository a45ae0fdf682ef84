"""What a machine or a chain computes once and keeps (``KeepsDerived``): the same numbers as computed afresh,
never written to, never pickled, and shared only where nothing it depends on differs."""

import dataclasses
import pickle
from importlib import resources

import numpy as np
import pytest

from microvib import load_rig
from microvib.loop.parameters import Parametrisation
from microvib.mechanics.small_motion import drive_response, state_space

DATA = resources.files("microvib.data")


def test_a_kept_response_is_the_response_computed_afresh_and_cannot_be_written(paper_model):
    f = np.linspace(2.0, 900.0, 97)
    kept = drive_response(paper_model, f)
    assert drive_response(paper_model, f) is kept               # computed once
    fresh = drive_response(paper_model.replace(), f)             # a new machine keeps nothing of the old
    assert fresh is not kept
    np.testing.assert_array_equal(kept, fresh)
    with pytest.raises(ValueError):
        kept[0, 0, 0] = 0.0
    other = drive_response(paper_model.replace(stiffness=1.1 * paper_model.stiffness), f)
    assert not np.allclose(other, kept)


def test_a_pickled_machine_carries_nothing_kept(paper_model):
    drive_response(paper_model, np.array([10.0, 20.0]))
    state_space(paper_model)
    copy = pickle.loads(pickle.dumps(paper_model))
    assert "_derived" not in copy.__dict__ and "_derived" in paper_model.__dict__
    np.testing.assert_array_equal(state_space(copy)[0], state_space(paper_model)[0])


def test_a_fit_shares_a_machine_across_chains_and_its_responses_are_those_of_fresh_rigs():
    rig = load_rig(DATA / "example_rig.toml")
    design = rig.design()
    shape = Parametrisation(design, {}, hold="zoh", delay=0.0, sample_rate=20_000.0)
    f = np.linspace(5.0, 900.0, 60)
    z = np.abs(np.random.default_rng(3).standard_normal(shape.p0.size)) * 0.5     # damping stays positive
    chain_only = z.copy()
    chain_only[shape.mechanical] += 0.3                           # the first chain parameter
    machine_too = z.copy()
    machine_too[0] += 0.3                                         # a base joint's x
    a, b, c = shape.rig(z), shape.rig(chain_only), shape.rig(machine_too)
    assert b.machine is a.machine and c.machine is not a.machine
    for r in (a, b, c):
        afresh = dataclasses.replace(r, machine=r.machine.replace(), plate=r.plate)
        np.testing.assert_allclose(r.response(f, 20_000.0), afresh.response(f, 20_000.0), rtol=0, atol=1e-15)
        np.testing.assert_allclose(r.chain_gains(), afresh.chain_gains(), rtol=0, atol=1e-15)
    assert not np.allclose(a.response(f, 20_000.0), b.response(f, 20_000.0))
    assert not np.allclose(a.response(f, 20_000.0), c.response(f, 20_000.0))
