"""Studies: many machines, each evaluated, on Dask (``microvib study``): how precisely a machine must be built.

Edge module beside :mod:`microvib.campaign`: it draws or sweeps machines (:mod:`.machines`), evaluates each
one as the command line would by hand (:mod:`.evaluate`: the design's plan played open loop, a campaign, the
normal modes or the envelope), runs them on a ``dask.distributed`` cluster and streams one row per machine
into ``results.csv`` (:mod:`.runner`), and reads the table back as figures (:mod:`.summary`): each figure's
distribution with P50/P95/P99, the fraction within a budget, the tolerances ranked by how much they drive
each figure, each figure against swept keys.

``run(...)`` (:func:`.runner.run`) returns the table as a pandas frame. Dask and pandas come with the
``study`` extra (``pip install "microvib[study]"``).
"""

from .evaluate import EVALUATIONS
from .machines import Sweep, parse_sweep
from .runner import run

__all__ = ["EVALUATIONS", "Sweep", "parse_sweep", "run"]
