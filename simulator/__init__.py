"""collector-sim: mobile data collection in cluster-based IoT networks."""

__version__ = "0.1.0"
