"""Studies: paper (not shipped; run each as ``python -m studies.paper.<name>``)."""
