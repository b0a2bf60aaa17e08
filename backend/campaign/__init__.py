"""Campaigns: many simulated flights (or a whole archive of recordings) spread over a Dask cluster.

`spec.py` the campaign file (typed) and its expansion into flights with stable ids; `flights.py` what a
worker does with them (fly, fly and diagnose); `store.py` the results written in parts as they finish
(resume) and gathered into one Parquet table; `engine.py` the Dask cluster (a LocalCluster started and
stopped by the command, or an existing scheduler) and the progress bar; `figures.py` the summary figures;
`archive.py` `qball diagnose --batch`.
"""
