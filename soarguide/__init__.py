"""soarguide: find thermals under cumulus clouds from a UAV's forward camera."""

__version__ = "0.1.0"
