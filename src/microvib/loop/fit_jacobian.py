"""The calibration's Jacobian: forward differences, the output matrix's entries a channel apart at once.

The fit's residual (:mod:`.calibration`) is, row by row, one measured channel's: an element of the identified
response ``H[f, i, :]``, a record's or a tone play's channel ``i``. The measured wrench is the output matrix
``O`` times what the rest of the chain gives (``y = O w``, :meth:`~microvib.machine.rig.VirtualRig.measuring_response`
and :meth:`~microvib.machine.rig.VirtualRig.chain_gains`), so entry ``O_ij`` moves only channel ``i``'s rows, and
moves them linearly. Entries of distinct channels (a column of ``O``) are therefore stepped together in one
evaluation and each read off its own channel's rows (Curtis, Powell & Reid's grouping of a sparse Jacobian's
columns): six evaluations instead of 36, the same Jacobian to rounding, since a forward difference of a linear
function is exact. A prior row (``z_k`` itself) belongs to its own parameter.

Every other column is the forward difference that ``scipy.optimize.least_squares`` takes with
``diff_step=REL_STEP``: a step of ``REL_STEP |z_k|`` (``sqrt(eps) max(1, |z_k|)`` where that rounds to nothing),
turned away from a bound it would cross, so that the fit's path is the one the library's own differences give.
(``least_squares`` groups columns only with ``jac_sparsity``, which forces its iterative trust-region solver.)
"""

from __future__ import annotations

import numpy as np

#: The relative forward-difference step (``least_squares``'s ``diff_step``).
REL_STEP = 1e-4


def forward_steps(z, lower, upper, rel_step: float = REL_STEP) -> np.ndarray:
    """Each parameter's forward-difference step (p,), as ``least_squares`` takes it for ``diff_step=rel_step``:
    relative to ``|z|``, and reversed (or cut to the room left) where it would leave ``[lower, upper]``."""
    z = np.asarray(z, dtype=float)
    sign = np.where(z >= 0, 1.0, -1.0)
    h = rel_step * sign * np.abs(z)
    h = np.where((z + h) - z == 0, np.sqrt(np.finfo(float).eps) * sign * np.maximum(1.0, np.abs(z)), h)
    below, above = z - lower, upper - z
    crosses = ((z + h) < lower) | ((z + h) > upper)
    fits = np.abs(h) <= np.maximum(below, above)
    h = np.where(crosses & fits, -h, h)
    h = np.where(~fits & (above >= below), above, h)
    return np.where(~fits & (above < below), -below, h)


def column_groups(channel_entries: dict, parameters: int) -> list:
    """The parameters stepped together: ``channel_entries`` maps a parameter to the one channel its residual rows
    move in (an output-matrix entry's row); those are grouped, no two of a channel in a group, greedily in order.
    Every other parameter is a group of its own. A list of lists of parameter indices."""
    groups, grouped = [], []
    for k in range(parameters):
        if k not in channel_entries:
            groups.append([k])
            continue
        for group in grouped:
            if all(channel_entries[j] != channel_entries[k] for j in group):
                group.append(k)
                break
        else:
            grouped.append([k])
            groups.append(grouped[-1])
    return groups


def grouped_jacobian(residual, z, f0, steps, groups, channel_entries: dict, row_channel, prior_row: dict
                     ) -> np.ndarray:
    """The Jacobian (m, p) of ``residual`` at ``z`` by forward differences, ``f0 = residual(z)``.

    Parameters
    ----------
    residual : callable
        ``residual(z)`` -> (m,): the data's rows, then the prior's.
    steps : ndarray (p,)
        :func:`forward_steps`.
    groups : list of list of int
        :func:`column_groups`.
    channel_entries : dict
        A grouped parameter's channel (its rows are the data rows of that channel, and its prior row).
    row_channel : ndarray (n_data,)
        The measured channel of each data row.
    prior_row : dict
        A parameter's own prior row (an index into the residual), where it has one.
    """
    z = np.asarray(z, dtype=float)
    J_transposed = np.zeros((z.size, f0.size))         # a column a row: contiguous writes
    rows_of = {c: np.flatnonzero(row_channel == c) for c in set(channel_entries.values())}
    for group in groups:
        trial = z.copy()
        trial[group] = z[group] + steps[group]
        df = residual(trial) - f0
        if len(group) == 1 and group[0] not in channel_entries:
            k = group[0]
            J_transposed[k] = df / ((z[k] + steps[k]) - z[k])
            continue
        for k in group:
            dx = (z[k] + steps[k]) - z[k]
            rows = rows_of[channel_entries[k]]
            J_transposed[k, rows] = df[rows] / dx
            if k in prior_row:
                J_transposed[k, prior_row[k]] = df[prior_row[k]] / dx
    return J_transposed.T
