"""Monte Carlo check of the tightening guarantees (issue 6 item 7; docs/montecarlo.md).

:mod:`.spec` (what is flown, seeding), :mod:`.run` (one run -> record), :mod:`.store`
(atomic per-run files, resume), :mod:`.runner` (dask.distributed or serial),
:mod:`.report` (``montecarlo.json``, Markdown, histogram) and :func:`.campaign.montecarlo`
(all of it, for the ``montecarlo`` CLI sub-command).
"""

from offline.montecarlo.spec import CampaignSpec, SpecError, bundle_digest, draw_mode, run_seed

__all__ = ["CampaignSpec", "SpecError", "bundle_digest", "draw_mode", "run_seed"]
