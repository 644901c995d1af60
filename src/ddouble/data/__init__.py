"""Logs and datasets: recording, storage, loading."""
