"""Studies: numerics (not shipped; run each as ``python -m studies.numerics.<name>``)."""
