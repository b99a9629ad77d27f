"""Studies: tasks (not shipped; run each as ``python -m studies.tasks.<name>``)."""
