"""sourcetrack: reproduce and extend active marine-pollution source tracking studies."""

__version__ = "0.1.0"
