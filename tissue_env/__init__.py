"""tissue_env: mechanics-based therapy control on a Self-Propelled Voronoi tissue."""
__version__ = "0.1.0"
