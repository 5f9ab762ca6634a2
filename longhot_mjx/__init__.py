"""longhot_mjx: the Long-HOT object-transport benchmark on MuJoCo/MJX and JAX."""

__version__ = "0.1.0"
