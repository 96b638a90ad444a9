"""Batch fitting of recorded datasets: resumable, batched, parallel (processes or Dask)."""

from occjax.fit.runner import FitSettings, expand_inputs, fit, rebuild_run_summary, run_recording
from occjax.fit.store import OutputLockedError, RecordingStore, recording_key

__all__ = [
    "FitSettings",
    "OutputLockedError",
    "RecordingStore",
    "expand_inputs",
    "fit",
    "rebuild_run_summary",
    "recording_key",
    "run_recording",
]
