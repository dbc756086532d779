"""Seeded random safety campaigns (``uavf campaign``, issue 11 item 5).

:mod:`~sitl_scenarios.campaign.families` draws scenes (scenario documents, validated by the project's loader)
as a pure function of (family, campaign seed, index); :mod:`~sitl_scenarios.campaign.score` flies one in fast
time and scores it; :mod:`~sitl_scenarios.campaign.runner` runs many on local processes or a Dask cluster and
summarises them; :mod:`~sitl_scenarios.campaign.plots` draws the histograms.  See ``docs/campaign.md``.
"""
