"""Parameter sweeps of the offline engine: specs, tasks, backends, the resumable table and its plots."""
