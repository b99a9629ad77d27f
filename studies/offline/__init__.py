"""Studies: offline (not shipped; run each as ``python -m studies.offline.<name>``)."""
