"""Campaigns: many scenarios per controller, on all cores or a Ray cluster, results in Parquet.

:mod:`~auvmj.campaign.spec` reads the campaign file and draws each episode's values;
:mod:`~auvmj.campaign.execute` runs batches of episodes on a backend (local processes or Ray);
:mod:`~auvmj.campaign.results` writes and reads the Parquet dataset; :mod:`~auvmj.campaign.report`
summarises it (``summary.json``, ``report.md``, plots, worst cases).
"""
