"""Reports and figures: the top of the edge below the command line (imports every layer beneath).

* :mod:`.reproduce`: ``microvib reproduce``, the paper end to end as one HTML report;
* :mod:`.campaign`: a campaign's HTML page;
* :mod:`.plots`: the figures (matplotlib, headless).
"""

from .campaign import campaign_report
from .reproduce import reproduce

__all__ = ["campaign_report", "reproduce"]
