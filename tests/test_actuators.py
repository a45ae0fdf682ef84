"""Voice coils and amplifiers (microvib.mechanics.actuators): the coil law's power balance, commands that give the force."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import make_interp_spline

from microvib.mechanics.actuators import Actuators
from microvib.errors import ModelError

COILS = dict(force_constant=[12.0, 12.3, 11.8, 12.1, 11.9, 12.2], resistance=3.2, inductance=2.5e-3)


def _signals(t):
    """A smooth force (n, 6) [N] with its rate, and a leg extension rate (n, 6) [m/s]."""
    k = np.arange(1, 7)
    force = 0.5 * np.sin(2 * np.pi * 37.0 * k * t[:, None] / 3) + 0.2 * np.cos(2 * np.pi * 91.0 * t[:, None])
    rate = (0.5 * 2 * np.pi * 37.0 * k / 3 * np.cos(2 * np.pi * 37.0 * k * t[:, None] / 3)
            - 0.2 * 2 * np.pi * 91.0 * np.sin(2 * np.pi * 91.0 * t[:, None]))
    leg_rate = 1e-3 * np.sin(2 * np.pi * 53.0 * t[:, None] + k)
    return force, rate, leg_rate


def test_electrical_power_is_mechanical_power_plus_heat_plus_magnetic_energy():
    coils = Actuators(**COILS, amplifier="voltage", amplifier_gain=10.0)
    t = np.linspace(0.0, 0.1, 20001)
    force, rate, leg_rate = _signals(t)
    _, current, voltage = coils.commands_for(force, rate, leg_rate)
    mechanical = force * leg_rate
    heat = coils.resistance * current**2
    magnetic = 0.5 * coils.inductance * current**2
    magnetic_rate = np.gradient(magnetic, t, axis=0, edge_order=2)
    inner = slice(5, -5)
    np.testing.assert_allclose((voltage * current)[inner], (mechanical + heat + magnetic_rate)[inner],
                               rtol=0, atol=1e-6 * np.abs(voltage * current).max())


@pytest.mark.parametrize("amplifier,bandwidth", [("voltage", None), ("current", 2000.0), ("current", None)])
def test_the_planned_command_gives_the_planned_force(amplifier, bandwidth):
    """Integrate the electrics under the commands (read between samples by a quintic spline): F = K i."""
    coils = Actuators(**COILS, amplifier=amplifier, amplifier_gain=2.0, current_bandwidth=bandwidth)
    t = np.arange(2001) / 20_000.0
    force, rate, leg_rate = _signals(t)
    command, current, _ = coils.commands_for(force, rate, leg_rate)
    if amplifier == "current" and bandwidth is None:
        np.testing.assert_allclose(coils.force_constant * coils.current_of(command), force, rtol=1e-14)
        return
    u = make_interp_spline(t, command, k=5)
    v = make_interp_spline(t, leg_rate, k=5)
    sol = solve_ivp(lambda s, i: coils.current_rate(u(s), i, v(s)), (t[0], t[-1]), current[0], t_eval=t,
                    method="DOP853", rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(coils.force_constant * sol.y.T, force, rtol=0, atol=1e-6 * np.abs(force).max())


def test_force_per_command_is_the_low_frequency_gain_and_the_back_emf_damps():
    voltage = Actuators(**COILS, amplifier="voltage", amplifier_gain=10.0)
    held = voltage.force_per_command([0.0])[0]
    np.testing.assert_allclose(held, voltage.force_constant * 10.0 / voltage.resistance)
    moving = voltage.force_per_command([0.0], leg_rate_per_force=np.full((1, 6), 1e-2))[0]
    assert np.all(np.abs(moving) < np.abs(held))
    current = Actuators(**COILS, amplifier="current", amplifier_gain=2.0, current_bandwidth=1000.0)
    assert abs(current.force_per_command([1000.0])[0, 0]) == pytest.approx(12.0 * 2.0 / np.sqrt(2), rel=1e-12)


@pytest.mark.parametrize("change,field", [({"amplifier": "pwm"}, "actuators.amplifier"),
                                          ({"resistance": -1.0}, "actuators.resistance"),
                                          ({"amplifier": "voltage", "inductance": 0.0}, "actuators.inductance"),
                                          ({"amplifier": "voltage", "current_bandwidth": 100.0},
                                           "actuators.current_bandwidth")])
def test_bad_actuators_name_the_key(change, field):
    with pytest.raises(ModelError) as info:
        Actuators(**{**COILS, **change})
    assert info.value.field == field
