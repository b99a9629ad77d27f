"""Studies: benchmark (not shipped; run each as ``python -m studies.benchmark.<name>``)."""
