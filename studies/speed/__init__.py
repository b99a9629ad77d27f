"""Studies: speed (not shipped; run each as ``python -m studies.speed.<name>``)."""
