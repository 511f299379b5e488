"""Machine description recorded beside every benchmark figure (`ropedyn.machine`)."""

from ropedyn.machine import machine_info

__all__ = ["machine_info"]
