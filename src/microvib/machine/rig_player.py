"""The virtual rig as a :class:`~microvib.machine.rig.Player`: noise drawn per drive, clipping counted, limits declared."""

from __future__ import annotations

import hashlib
import itertools

import numpy as np

from .rig import VirtualRig


class RigPlayer:
    """The virtual rig as a :class:`Player` whose noise differs from play to play, as hardware's: drawn from the
    rig's seed and the drive's bytes (the same drive, the same measurement)."""

    def __init__(self, rig: VirtualRig):
        self.rig = rig
        #: drive samples the rig clipped at its coils' limit in the last play (over all legs)
        self.last_clipped = 0

    @property
    def declared_limits(self):
        """The limits the rig's machine declares (:class:`~microvib.planning.limits.PlayLimits`): a loop checks every
        play against them before playing it."""
        from .limits import PlayLimits
        return PlayLimits.declared_by(self.rig.machine, "the rig")

    def play(self, time, drive):
        digest = hashlib.sha256(np.ascontiguousarray(drive, dtype=float).tobytes()).hexdigest()
        run = self.rig.for_drive(digest).run(time, drive)
        self.last_clipped = int(run.saturated_samples)
        return run.measured

    def stream(self, blocks):
        """:meth:`VirtualRig.stream`, its noise drawn from the first block's bytes; what it clips is counted."""
        pieces = iter(blocks)
        first = next(pieces, None)
        self.last_clipped = 0
        if first is None:
            return iter(())
        digest = hashlib.sha256(np.ascontiguousarray(first[1], dtype=float).tobytes()).hexdigest()
        return self.rig.for_drive(digest).stream(itertools.chain([first], pieces), counted=self)
