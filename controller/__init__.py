"""rtp-battery: a home-battery controller for ComEd Hourly Pricing."""

__version__ = "0.1.0"
