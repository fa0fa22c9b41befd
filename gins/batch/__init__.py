"""Fleet scale: every log of many gliders through the pipeline, resumable, as one dataset.

>>> from gins.batch import run_batch
>>> res = run_batch("fleet/", "calibration/default-mems.toml", "out-fleet/", jobs=2)
>>> res.summary()["done"]

``inputs`` finds the logs and hashes them (``remote``: by fsspec URL), ``calibration`` fits each
glider's magnetometer once for its dives, ``worker`` runs one input (on a pool process or a Dask
worker), ``executors`` says where, ``partition`` lays out the dataset, ``dives`` keeps each
glider's dive table, ``manifest`` the record a run resumes from, ``runner`` drives a run and
``report`` writes the per-glider summary.
"""

from gins.batch.runner import BatchResult, run_batch
from gins.batch.worker import Settings

__all__ = ["BatchResult", "Settings", "run_batch"]
